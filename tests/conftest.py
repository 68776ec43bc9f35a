from collections.abc import Iterator

import numpy as np
import pytest

from sim import kernels


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


@pytest.fixture
def backend() -> Iterator[None]:
    """Restore the process's concentration backend (``sim.kernels``) after a test switches it."""
    was = kernels.backend()
    yield
    kernels.set_backend(was)


@pytest.fixture
def compiled(backend: None) -> None:
    """The compiled backend, loaded, for one test (the previous one restored after)."""
    kernels.set_backend("compiled")
    kernels.warm_up()
