"""The onboard anemometer on the companion port: UDP datagrams, as a companion computer
would forward them to the pilot (``plume-pilot fly --wind udp:HOST:PORT`` reads them).

One JSON object per datagram, at ``sensors.anemometer.rate_hz`` sim time::

    {"t_s": 12.3, "next_t_s": 12.4, "north_m_s": 0.05, "east_m_s": 1.98}

``t_s`` is the sensor's clock (sim seconds since boot, the clock of the vehicle's
``time_boot_ms``); ``next_t_s`` the sim time of its next reading (the first autopilot step at
or after the next due time; ``null`` when ``silent_after_s`` stops it before then). With the
two a lockstep pilot orders the readings by sim time, not by when they reach its socket: it
uses the newest stamped at or before its vehicle time and waits for one it knows is due
(``plume_pilot.sensors.input``), so its flight is a function of the seed although the
datagrams travel on their own port. A reader that knows only ``t_s`` ignores the key.

north/east are the air's velocity in local NED where it blows TO (the convention of
WIND_COV): the wind at the vehicle as the plume sees it (``WindEstimator.at_vehicle_ne``)
plus white noise of ``sensors.anemometer.noise_m_s`` per component, from the anemometer's own seeded stream
(``sim.sitl.streams.Stream.ANEMOMETER``), so serving it changes no other number of the flight.
``sensors.anemometer.silent_after_s`` stops it (a failed sensor: the pilot's wind goes stale).
"""

from __future__ import annotations

import json
import socket

from sim.sitl.autopilot import SitlAutopilot
from sim.sitl.streams import Stream, stream


class AnemometerPort:
    """Sends the anemometer's readings to ``host:port`` while the SITL runs."""

    def __init__(self, ap: SitlAutopilot, host: str, port: int) -> None:
        self.ap = ap
        self.params = ap.scenario.sensors.anemometer
        self.address = (host, int(port))
        self.period_us = int(round(1e6 / self.params.rate_hz))
        self.next_us = 0
        self.rng = stream(ap.seed, Stream.ANEMOMETER)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sent = 0
        self.tx_errors = 0

    def reading(self) -> dict:
        """One reading now (draws its noise); call it once ``next_us`` is the next due time."""
        n, e = self.ap.wind.at_vehicle_ne()
        s = self.params.noise_m_s
        if s > 0:
            dn, de = self.rng.normal(0.0, s, 2)
            n, e = n + float(dn), e + float(de)
        return {
            "t_s": round(self.ap.t_s, 6),
            "next_t_s": self._next_reading_s(),
            "north_m_s": n,
            "east_m_s": e,
        }

    def _next_reading_s(self) -> float | None:
        """The sim time of the next reading: the first later step at or after ``next_us`` (a
        tick follows every step of ``step_us``), None if the sensor is silent by then (the
        test :meth:`tick` makes)."""
        t, step = self.ap.t_us, self.ap.step_us
        at_us = t + max(1, -(-(self.next_us - t) // step)) * step
        silent = self.params.silent_after_s
        if silent is not None and at_us * 1e-6 >= silent:
            return None
        return round(at_us * 1e-6, 6)

    def tick(self) -> None:
        """Send the reading if one is due (call after every autopilot step)."""
        t = self.ap.t_us
        if t < self.next_us:
            return
        self.next_us = max(self.next_us + self.period_us, t)
        silent = self.params.silent_after_s
        if silent is not None and self.ap.t_s >= silent:
            return
        buf = json.dumps(self.reading()).encode()
        try:
            self.sock.sendto(buf, self.address)
            self.sent += 1
        except OSError:
            # Nobody listening yet (ECONNREFUSED on loopback) is a lost reading, not a failure.
            self.tx_errors += 1

    def close(self) -> None:
        self.sock.close()
