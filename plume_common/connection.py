"""MAVLink connection strings, one parser for the pilot (``plume-pilot fly --connect``) and
the SITL (``--mavlink``): pymavlink's forms and MAVSDK's, normalised to pymavlink's; a bad
one is a ValueError naming the string and what is wrong with it."""

from __future__ import annotations

import re
import socket
from collections.abc import Callable

_FORMS = (
    "udpin:HOST:PORT, udpout:HOST:PORT, udp:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT, "
    "/dev/ttyX[:BAUD], COMn[:BAUD], or MAVSDK udp://[HOST]:PORT, udpin://HOST:PORT, "
    "udpout://HOST:PORT, tcp://HOST:PORT, serial:///dev/ttyX[:BAUD]"
)
# pymavlink scheme -> does it send to HOST (so HOST and a non-zero PORT are needed)?
_NET_SCHEMES = {"udpin": False, "udp": False, "udpout": True, "udpbcast": True, "tcp": True, "tcpin": False}
# MAVSDK scheme -> pymavlink scheme. MAVSDK's udp://[HOST]:PORT listens.
_MAVSDK_SCHEMES = {"udp": "udpin", "udpin": "udpin", "udpout": "udpout", "tcp": "tcp", "tcpin": "tcpin"}
_SERIAL = re.compile(r"(/dev/[^\s:]+|COM[0-9]+)(?::([0-9]+))?", re.IGNORECASE)


def normalize_url(url: str) -> str:
    """The one parser of MAVLink connection strings: pymavlink forms (``udpin:0.0.0.0:14540``,
    ``udpout:H:P``, ``tcp:H:P``, ``/dev/ttyUSB0:57600``, ``COM3:57600``) and MAVSDK forms
    (``udp://:14540`` listens, ``udpin://H:P``, ``udpout://H:P``, ``tcp://H:P``,
    ``serial:///dev/ttyUSB0:57600``). Returns pymavlink's form; anything else is a
    ValueError naming the string and what is wrong with it."""
    if not isinstance(url, str):
        raise ValueError(f"connection string: must be a string, got {url!r}")
    u = url.strip()
    if "://" in u:
        scheme, rest = u.split("://", 1)
        scheme = scheme.lower()
        if scheme == "serial":
            return _serial(url, rest)
        if scheme not in _MAVSDK_SCHEMES:
            raise ValueError(f"connection string {url!r}: unknown scheme {scheme!r}:// (expected {_FORMS})")
        host, sep, port = rest.rpartition(":")
        if not sep:
            raise ValueError(f"connection string {url!r}: expected HOST:PORT after {scheme}://")
        if scheme == "udp" and not host:
            host = "0.0.0.0"
        return _network(url, _MAVSDK_SCHEMES[scheme], host, port)
    scheme, sep, rest = u.partition(":")
    if sep and scheme.lower() in _NET_SCHEMES:
        host, sep, port = rest.rpartition(":")
        if not sep:
            raise ValueError(f"connection string {url!r}: expected HOST:PORT after {scheme}:")
        return _network(url, scheme.lower(), host, port)
    if _SERIAL.fullmatch(u):
        return _serial(url, u)
    raise ValueError(f"connection string {url!r}: not a connection string (expected {_FORMS})")


def check_resolves(url: str, resolve: Callable[..., object] | None = None) -> None:
    """A network connection string (pymavlink form, as :func:`normalize_url` returns) whose
    host name does not resolve is a ValueError naming the host and why; serial devices and
    numeric addresses pass. Call it before connecting: pymavlink would otherwise fail later,
    or a listener would wait for a heartbeat that cannot come. ``resolve`` is
    ``socket.getaddrinfo`` unless given (tests inject one)."""
    scheme, sep, rest = url.partition(":")
    if not sep or scheme not in _NET_SCHEMES:
        return
    host, _, port = rest.rpartition(":")
    try:
        # IPv4, as pymavlink's sockets are.
        (resolve or socket.getaddrinfo)(host, int(port), socket.AF_INET)
    except (OSError, UnicodeError) as e:  # socket.gaierror is an OSError
        why = getattr(e, "strerror", None) or e
        raise ValueError(f"connection string {url!r}: host {host!r} does not resolve ({why})") from None


def _network(url: str, scheme: str, host: str, port: str) -> str:
    if not host or any(c.isspace() for c in host) or ":" in host:
        raise ValueError(f"connection string {url!r}: host must be a name or an IPv4 address, got {host!r}")
    if not (port.isdigit() and int(port) <= 65535):
        raise ValueError(f"connection string {url!r}: port must be a number 0-65535, got {port!r}")
    if _NET_SCHEMES[scheme] and int(port) == 0:
        raise ValueError(f"connection string {url!r}: port 0 cannot be sent to (use 1-65535)")
    return f"{scheme}:{host}:{int(port)}"


def _serial(url: str, spec: str) -> str:
    m = _SERIAL.fullmatch(spec.strip())
    if m is None:
        raise ValueError(
            f"connection string {url!r}: a serial device is /dev/... or COMn, optionally :BAUD, got {spec!r}"
        )
    dev, baud = m.group(1), m.group(2)
    if baud is not None and int(baud) <= 0:
        raise ValueError(f"connection string {url!r}: baud must be > 0, got {baud}")
    if dev.upper().startswith("COM"):
        dev = dev.upper()
    return dev if baud is None else f"{dev}:{int(baud)}"


def udp_host_port(text: str, what: str) -> tuple[str, int]:
    """(host, port) of a companion port given as ``udp:HOST:PORT`` (or ``udp://HOST:PORT``),
    as the pilot reads one (``--odour``, ``--wind``) and the SITL serves one
    (``--anemometer``). A bad one is a ValueError that starts with ``what``."""
    kind, sep, rest = text.partition(":")
    if kind.strip().lower() != "udp" or not sep:
        raise ValueError(f"{what}: expected udp:HOST:PORT, got {text!r}")
    host, colon, port = rest.removeprefix("//").rpartition(":")
    if not colon or not host:
        raise ValueError(f"{what}: udp needs HOST:PORT, e.g. udp:0.0.0.0:14600, got {text!r}")
    if not port.isdigit() or not 1 <= int(port) <= 65535:
        raise ValueError(f"{what}: udp port must be 1..65535, got {text!r}")
    return host, int(port)
