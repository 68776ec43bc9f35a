"""A :class:`Vehicle` whose odour and/or wind come from companion-computer sensors.

``OdourVehicle(backend, source, wind=anemometer)`` delegates everything to ``backend`` and
replaces the odour in its telemetry (``Telemetry.odour`` / ``odour_age_s``) and
``odour_peak_since`` with ``source``'s readings, and the wind (``wind_ned_m_s`` /
``wind_age_s``) with ``wind``'s, so the mission runner sees them exactly as it sees the
autopilot's: a missing or stale odour reading is the runner's "odour stale" failsafe (no
detection), a missing or stale wind reading its wind failsafe (hold, never fly blind). Each
is optional (None: the backend's own, through MAVLink).

On a lockstep backend (``backend.lockstep``: the bundled SITL's ``--lockstep``) the sources
are started in lockstep: a sim-clocked sensor (the SITL's ``--anemometer`` port) is read at
the vehicle time of each snapshot, the newest reading stamped at or before it, after waiting
for any reading due by then (:meth:`plume_pilot.sensors.input.OdourSource.wait_due`), so
the flight is a function of the seed alone, however the datagrams were timed.
"""

from __future__ import annotations

import threading
from dataclasses import replace
from typing import Any

from plume_pilot.sensors.input import OdourSource
from plume_pilot.vehicle.base import Autopilot, Telemetry, Vehicle, VehicleError

# Wall seconds to wait for a sim-clocked reading that is due (already sent by the simulator,
# before the MAVLink of its step): generous, as a loaded machine may stall the reader thread.
DUE_TIMEOUT_S = 10.0


class OdourVehicle(Vehicle):
    """``backend`` with its odour from ``source`` and its wind from ``wind`` (either None:
    the backend's). The sources are started once the backend is connected (their readings
    are stamped with the backend's vehicle time, read from ``backend.telemetry().t_s`` on
    arrival) and closed with the vehicle."""

    def __init__(
        self,
        backend: Vehicle,
        source: OdourSource | None,
        wind: OdourSource | None = None,
        *,
        due_timeout_s: float = DUE_TIMEOUT_S,
    ) -> None:
        self.backend, self.source, self.wind = backend, source, wind
        self._sources = [s for s in (source, wind) if s is not None]
        self._lockstep = getattr(backend, "lockstep", False) is True
        self.due_timeout_s = float(due_timeout_s)
        self._lock = threading.Lock()
        self._t_s = 0.0  # newest vehicle time seen, for a stamp when the backend fails
        self._given_t_s: float | None = None  # vehicle time of the newest snapshot handed out
        # A failure the reader thread's telemetry() call raised (a backend may raise a log
        # failure once): handed to the runner's next call instead of being lost.
        self._deferred: VehicleError | None = None

    @property
    def autopilot(self) -> Autopilot:  # type: ignore[override]  # a read-only view of the base's attribute
        return self.backend.autopilot

    def __getattr__(self, name: str) -> object:
        # Backend extras (statustext, sessions, ...) stay reachable through the wrapper.
        if name in ("backend", "source", "wind", "_sources", "_lockstep"):
            raise AttributeError(name)
        return getattr(self.backend, name)

    # ---- the clock the readings are stamped with (reader thread)
    def _vehicle_time_s(self) -> float:
        try:
            t = self.backend.telemetry().t_s
        except VehicleError as e:
            with self._lock:
                self._deferred = self._deferred or e
                return self._t_s
        with self._lock:
            self._t_s = max(self._t_s, t)
        return t

    def _raise_deferred(self) -> None:
        with self._lock:
            e, self._deferred = self._deferred, None
        if e is not None:
            raise e

    def _newest(self, source: OdourSource, t_s: float, went_back: bool) -> tuple[Any, float | None]:
        """(value, age) of the newest reading at vehicle time ``t_s``; (None, None) if none."""
        if self._lockstep:
            if went_back:
                source.forget_after(t_s)
            source.wait_due(t_s, self.due_timeout_s)
        if source.sim_clocked:
            # Stamped with its sim time: readings ahead of t_s are the simulator's lead.
            at = source.at(t_s)
            return (None, None) if at is None else (at[1], max(0.0, t_s - at[0]))
        last = source.latest()
        if last is not None and last[0] > t_s + 1e-6:
            # Stamped ahead of the vehicle's clock: the clock went back (autopilot reboot).
            source.forget_after(t_s)
            last = source.latest()
        if last is None:
            return None, None
        return last[1], max(0.0, t_s - last[0])

    def _with_odour(self, tel: Telemetry) -> Telemetry:
        with self._lock:
            self._t_s = max(self._t_s, tel.t_s)
            went_back = self._given_t_s is not None and tel.t_s < self._given_t_s - 1e-6
            self._given_t_s = tel.t_s
        if self.source is not None:
            value, age = self._newest(self.source, tel.t_s, went_back)
            tel = replace(tel, odour=value, odour_age_s=age)
        if self.wind is not None:
            value, age = self._newest(self.wind, tel.t_s, went_back)
            tel = replace(tel, wind_ned_m_s=value, wind_age_s=age)
        return tel

    # ---- Vehicle interface
    def connect(self, timeout_s: float = 10.0) -> None:
        self.backend.connect(timeout_s)
        for s in self._sources:
            s.start(self._vehicle_time_s, lockstep=self._lockstep)

    def telemetry(self) -> Telemetry:
        self._raise_deferred()
        return self._with_odour(self.backend.telemetry())

    def wait_until(self, t_s: float, timeout_s: float) -> Telemetry:
        self._raise_deferred()
        return self._with_odour(self.backend.wait_until(t_s, timeout_s))

    def odour_peak_since(self, t_s: float) -> float | None:
        """The strongest reading stamped at or after ``t_s`` (see OdourSource.peak_since)."""
        if self.source is None:
            return self.backend.odour_peak_since(t_s)
        if self.source.sim_clocked:  # not the readings the simulator sent ahead of the snapshot
            with self._lock:
                until = self._given_t_s
            return self.source.peak_since(t_s, until_s=until)
        return self.source.peak_since(t_s)

    def odour_stats(self) -> dict:
        """The source's counts (readings, malformed, ...), for the flight's record."""
        return self.source.stats() if self.source is not None else {"source": "mavlink"}

    def wind_stats(self) -> dict:
        """The anemometer's counts, for the flight's record."""
        return self.wind.stats() if self.wind is not None else {"source": "mavlink"}

    def arm(self) -> None:
        self.backend.arm()

    def takeoff(self, altitude_m: float) -> None:
        self.backend.takeoff(altitude_m)

    def start_offboard(self) -> None:
        self.backend.start_offboard()

    def set_velocity(self, north_m_s: float, east_m_s: float, down_m_s: float) -> None:
        self.backend.set_velocity(north_m_s, east_m_s, down_m_s)

    def stop_commanding(self) -> None:
        self.backend.stop_commanding()

    def hold(self) -> None:
        self.backend.hold()

    def land(self) -> None:
        self.backend.land()

    def return_to_launch(self) -> None:
        self.backend.return_to_launch()

    def stream_stats(self) -> dict:
        return self.backend.stream_stats()

    def close(self) -> None:
        try:
            self.backend.close()
        finally:
            for s in self._sources:
                s.close()
