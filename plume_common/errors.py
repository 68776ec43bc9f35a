"""The error a parameter out of its valid range raises, in the world's configuration (``sim``)
and the pilot's mission alike, so the loaders can name the key."""


class ParameterError(ValueError):
    """A physical or numerical parameter is out of its valid range.

    ``parameter`` names the offending field so loaders can point at the YAML key.
    """

    def __init__(self, parameter: str, reason: str) -> None:
        super().__init__(f"{parameter}: {reason}")
        self.parameter = parameter
        self.reason = reason
