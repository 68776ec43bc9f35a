"""The onboard anemometer's readings (``plume-pilot fly --wind serial:... | udp:...``).

The wind is the air's velocity in local NED, where it blows TO (the convention of
``Telemetry.wind_ned_m_s`` and of PX4's WIND_COV), north and east, m/s: the companion's
anemometer driver has already rotated the sensor's reading out of the body frame with the
autopilot's heading and removed the vehicle's own motion (the SITL's anemometer,
``plume-pilot sitl --anemometer``, reports exactly that, plus its noise).

Formats (ASCII / UTF-8 JSON, one reading per line or datagram; the odour's conventions):

* serial: ``<north_m_s> <east_m_s>`` or ``<sensor_time_s> <north_m_s> <east_m_s>`` (space,
  tab or comma between), each line ending in ``\\n``. Blank lines are ignored.
* udp: ``{"north_m_s": 0.1, "east_m_s": 2.0}`` with optional ``"t_s"`` (the sensor's clock)
  and ``"next_t_s"`` (a sim-clocked sensor's, the bundled SITL's: :mod:`.input`); other keys
  are ignored.

Stamping with vehicle time on arrival, reordering, malformed readings (counted and warned
about once, never used) are :class:`plume_pilot.sensors.input.OdourSource`'s, the same code
as the odour's. A reading older than the mission's ``failsafes.wind_stale_s`` is the wind
failsafe: hold position, never fly blind.
"""

from __future__ import annotations

import json
import math

from plume_pilot.sensors.readings import (
    MalformedReading,
    Reading,
    _json_number,
    _number,
    datagram_fields,
    datagram_reading,
    line_fields,
)


def parse_wind_line(raw: bytes) -> Reading | None:
    """One serial line (without its ``\\n``) -> a reading (value (north, east)); None if blank."""
    parsed = line_fields(raw)
    if parsed is None:
        return None
    text, f = parsed
    if len(f) == 2:
        return Reading((_number(f[0], "north_m_s"), _number(f[1], "east_m_s")))
    if len(f) == 3:
        return Reading(
            (_number(f[1], "north_m_s"), _number(f[2], "east_m_s")), _number(f[0], "sensor_time_s")
        )
    raise MalformedReading(
        f"expected '<north_m_s> <east_m_s>' or '<sensor_time_s> <north_m_s> <east_m_s>', got {text[:40]!r}"
    )


def parse_wind_datagram(raw: bytes) -> Reading:
    """One UDP datagram -> a reading: ``{"north_m_s": n, "east_m_s": e, "t_s": optional}``."""
    obj, t = datagram_fields(raw, ("north_m_s", "east_m_s"))
    return datagram_reading(obj, (_json_number(obj, "north_m_s"), _json_number(obj, "east_m_s")), t)


def format_wind_line(north_m_s: float, east_m_s: float, sensor_t_s: float | None = None) -> bytes:
    """The serial line for a reading (what an anemometer driver writes), with its ``\\n``."""
    head = f"{sensor_t_s:.3f} " if sensor_t_s is not None else ""
    return f"{head}{north_m_s:.4f} {east_m_s:.4f}\n".encode("ascii")


def format_wind_datagram(
    north_m_s: float, east_m_s: float, sensor_t_s: float | None = None, next_t_s: float | None = None
) -> bytes:
    """The UDP datagram for a reading; ``next_t_s`` (with ``sensor_t_s``; ``math.inf``: none
    follows) makes it sim-clocked, as the bundled SITL's."""
    obj: dict = {"north_m_s": north_m_s, "east_m_s": east_m_s}
    if sensor_t_s is not None:
        obj["t_s"] = sensor_t_s
    if next_t_s is not None:
        obj["next_t_s"] = None if math.isinf(next_t_s) else next_t_s
    return json.dumps(obj).encode("utf-8")
