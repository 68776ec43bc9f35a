"""What a companion sensor's reading is, and the checks every format shares (limits,
numbers that must be finite); the formats are in :mod:`.input` (odour) and :mod:`.wind`."""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass

# Longest line / datagram taken as a reading; longer is malformed (a runaway stream).
MAX_LINE_BYTES = 256
MAX_DATAGRAM_BYTES = 1024

_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
_SEPARATORS = re.compile(r"[\s,]+")


class MalformedReading(ValueError):
    """A line or datagram that is not a reading (the message says why)."""


@dataclass(frozen=True)
class Reading:
    """``value``: a concentration (odour) or (north, east) m/s (wind). ``next_t_s``: a
    sim-clocked reading's (the bundled SITL's datagrams) sim time of the sensor's next
    reading, ``math.inf`` if it sends no more; None for any other sensor."""

    value: float | tuple[float, float]
    sensor_t_s: float | None = None
    next_t_s: float | None = None


def _number(text: str, what: str) -> float:
    if not _NUMBER.fullmatch(text):
        raise MalformedReading(f"{what}: not a number: {text[:40]!r}")
    x = float(text)
    if not math.isfinite(x):
        raise MalformedReading(f"{what}: not finite: {text[:40]!r}")
    return x


def _json_number(obj: dict, key: str) -> float:
    x = obj[key]
    # bool is an int in Python; a true/false is no concentration.
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        raise MalformedReading(f"{key}: not a number: {x!r:.40}")
    x = float(x)
    if not math.isfinite(x):
        raise MalformedReading(f"{key}: not finite: {x!r}")
    return x


def line_fields(raw: bytes) -> tuple[str, list[str]] | None:
    """One serial line (without its ``\\n``) -> its text and fields (split at white space or
    commas); None for a blank line. Too long or not ASCII: :class:`MalformedReading`."""
    if len(raw) > MAX_LINE_BYTES:
        raise MalformedReading(f"line longer than {MAX_LINE_BYTES} bytes")
    try:
        text = raw.decode("ascii").strip()
    except UnicodeDecodeError:
        raise MalformedReading(f"not ASCII: {raw[:40]!r}") from None
    if not text:
        return None
    return text, _SEPARATORS.split(text)


def datagram_fields(raw: bytes, keys: tuple[str, ...]) -> tuple[dict, float | None]:
    """One UDP datagram -> its JSON object, holding every one of ``keys``, and its optional
    sensor time ``t_s``. Too long, not JSON, not such an object: :class:`MalformedReading`."""
    if len(raw) > MAX_DATAGRAM_BYTES:
        raise MalformedReading(f"datagram longer than {MAX_DATAGRAM_BYTES} bytes")
    try:
        obj = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError):
        raise MalformedReading(f"not JSON: {raw[:40]!r}") from None
    if not isinstance(obj, dict) or any(k not in obj for k in keys):
        named = " and ".join(f'"{k}"' for k in keys)
        raise MalformedReading(f"expected a JSON object with {named}, got {raw[:40]!r}")
    return obj, (_json_number(obj, "t_s") if obj.get("t_s") is not None else None)


def datagram_reading(obj: dict, value: float | tuple[float, float], sensor_t_s: float | None) -> Reading:
    """The reading of a datagram's object, with its ``next_t_s`` if it has the key (a
    sim-clocked sensor: ``t_s`` is then on the vehicle's clock; ``null``: no further reading)."""
    if "next_t_s" not in obj:
        return Reading(value, sensor_t_s)
    if sensor_t_s is None:
        raise MalformedReading('"next_t_s" without "t_s": a sim-clocked reading needs its time')
    nxt = math.inf if obj["next_t_s"] is None else _json_number(obj, "next_t_s")
    if nxt <= sensor_t_s:
        raise MalformedReading(f"next_t_s: must be after t_s ({sensor_t_s}), got {nxt}")
    return Reading(value, sensor_t_s, nxt)
