"""The one validation helper every dataclass uses: errors name the parameter."""

from __future__ import annotations

import math

import pytest

from plume_common.dataconf import check_finite, check_int, check_positive, check_range


def test_check_positive():
    check_positive("x_m", 1e-9)
    check_positive("x_m", 0.0, allow_zero=True)
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match=r"^x_m: must be > 0, got"):
            check_positive("x_m", bad)
    with pytest.raises(ValueError, match=r"^x_m: must be >= 0, got -1"):
        check_positive("x_m", -1, allow_zero=True)


def test_check_finite_and_numbers_only():
    check_finite("n_m", -3)
    with pytest.raises(ValueError, match="^n_m: must be finite"):
        check_finite("n_m", math.inf)
    for bad in ("3", True, None):
        with pytest.raises(ValueError, match="^n_m: must be a number"):
            check_finite("n_m", bad)


def test_check_range():
    check_range("f", 0.0, 0.0, 1.0)
    check_range("f", 1.0, 0.0, 1.0)
    with pytest.raises(ValueError, match=r"^f: must be in \[0, 1\], got 1.5"):
        check_range("f", 1.5, 0.0, 1.0)
    with pytest.raises(ValueError, match=r"^pct: must be in \[0, 100\), got 100"):
        check_range("pct", 100, 0.0, 100.0, hi_open=True)
    with pytest.raises(ValueError, match="^f: must be in"):
        check_range("f", math.nan, 0.0, 1.0)


def test_check_int():
    check_int("k", 0, 0)
    for bad in (-1, 1.0, True):
        with pytest.raises(ValueError, match="^k: must be an integer >= 0"):
            check_int("k", bad, 0)
