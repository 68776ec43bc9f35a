"""The mean wind's frame, in which a point-source plume's detections are ranked: how far
upwind each lies (:class:`WindFrame`), and the leash that cuts the upwind component of a
command past the newest detection (:func:`leash_velocity`)."""

from __future__ import annotations

import math

Vec2 = tuple[float, float]


class WindFrame:
    """Unit vector of the mean (downwind) wind direction, averaged over ``tau_s`` of vehicle
    time: the puffs travel with the mean flow, the instantaneous wind meanders."""

    def __init__(self, tau_s: float) -> None:
        self.tau_s = tau_s
        self._mean: Vec2 | None = None
        self._t_s: float | None = None

    def update(self, t_s: float, wind_ne_m_s: Vec2 | None) -> None:
        if wind_ne_m_s is None or not all(math.isfinite(w) for w in wind_ne_m_s):
            return
        if math.hypot(*wind_ne_m_s) < 1e-6:
            return
        if self._mean is None:
            self._mean = (float(wind_ne_m_s[0]), float(wind_ne_m_s[1]))
        else:
            k = min(1.0, max(0.0, t_s - (self._t_s or t_s)) / self.tau_s)
            self._mean = (
                self._mean[0] + k * (wind_ne_m_s[0] - self._mean[0]),
                self._mean[1] + k * (wind_ne_m_s[1] - self._mean[1]),
            )
        self._t_s = t_s

    @property
    def downwind(self) -> Vec2 | None:
        """The downwind unit vector (north, east); None before a usable wind."""
        if self._mean is None:
            return None
        w = math.hypot(*self._mean)
        return None if w < 1e-6 else (self._mean[0] / w, self._mean[1] / w)

    def along_m(self, ne_m: Vec2) -> float:
        """Position along the mean wind (downwind positive), m."""
        u = self.downwind or (1.0, 0.0)
        return ne_m[0] * u[0] + ne_m[1] * u[1]


def leash_velocity(
    pos_ne_m: Vec2, vel_ne_m_s: Vec2, last_ne_m: Vec2, downwind: Vec2, max_upwind_m: float
) -> tuple[Vec2, bool]:
    """The command with its upwind component removed once the vehicle is more than
    ``max_upwind_m`` upwind of the newest detection ``last_ne_m``; and whether it was."""
    upwind_of_last = (last_ne_m[0] - pos_ne_m[0]) * downwind[0] + (last_ne_m[1] - pos_ne_m[1]) * downwind[1]
    if upwind_of_last < max_upwind_m:
        return vel_ne_m_s, False
    v_down = vel_ne_m_s[0] * downwind[0] + vel_ne_m_s[1] * downwind[1]
    if v_down >= 0.0:
        return vel_ne_m_s, True
    return (vel_ne_m_s[0] - v_down * downwind[0], vel_ne_m_s[1] - v_down * downwind[1]), True
