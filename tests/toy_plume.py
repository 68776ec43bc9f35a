"""A toy odour plume for the pilot's tests on the fake vehicle: Gaussian across a constant
wind, weaker downwind, intermittent in seeded blocks of time. Not the puff model (``sim``):
a plume whose shape a test can reason about."""

from __future__ import annotations

import math

import numpy as np


class ConePlume:
    """Odour of the plume from ``src`` (n, e) along ``wind`` at ``(t, ned)``. Only at
    x >= ``x_start_m`` (x downwind of the source, y across), ``amp / (1 + x)`` times a
    Gaussian in y of width ``sigma0_m + sigma_per_m * x``; each block of ``block_s`` is on
    with probability ``p_on`` (seeded, drawn when a reading first falls in it in the plume);
    none from ``off_after_s`` on."""

    def __init__(
        self,
        src: tuple[float, float] = (20.0, 0.0),
        wind: tuple[float, float] = (-1.0, 0.0),
        seed: int = 0,
        amp: float = 10.0,
        block_s: float = 0.3,
        p_on: float = 0.6,
        x_start_m: float = -0.5,
        sigma0_m: float = 0.5,
        sigma_per_m: float = 0.15,
        off_after_s: float | None = None,
    ) -> None:
        self.src, self.wind = src, wind
        self.rng = np.random.default_rng(seed)
        self.block_s, self.p_on, self.amp = block_s, p_on, amp
        self.x_start_m, self.sigma0_m, self.sigma_per_m = x_start_m, sigma0_m, sigma_per_m
        self.off_after_s = off_after_s
        self._on: dict[int, bool] = {}

    def __call__(self, t: float, ned) -> float:
        if self.off_after_s is not None and t >= self.off_after_s:
            return 0.0
        w = math.hypot(*self.wind)
        ux, uy = self.wind[0] / w, self.wind[1] / w
        dn, de = ned[0] - self.src[0], ned[1] - self.src[1]
        x, y = dn * ux + de * uy, -dn * uy + de * ux
        if x < self.x_start_m:
            return 0.0
        k = int(t / self.block_s)
        if k not in self._on:
            self._on[k] = bool(self.rng.random() < self.p_on)
        if not self._on[k]:
            return 0.0
        sig = self.sigma0_m + self.sigma_per_m * max(x, 0.0)
        return self.amp / (1 + max(x, 0.0)) * math.exp(-y * y / (2 * sig * sig))
