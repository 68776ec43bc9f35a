"""Errors raised by the simulated world."""


class ParameterError(ValueError):
    """A physical or numerical parameter is out of its valid range.

    ``parameter`` names the offending field so loaders can point at the YAML key.
    """

    def __init__(self, parameter: str, reason: str) -> None:
        super().__init__(f"{parameter}: {reason}")
        self.parameter = parameter
        self.reason = reason
