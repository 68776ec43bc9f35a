"""MAVSDK 4.x (the native binding) against a SITL subprocess on a free loopback port: the
SITL udpouts to a port MAVSDK binds (udpin), MAVSDK discovers the autopilot, and on leaving
both are stopped (the SITL terminated, killed if it lingers) and the SITL must have exited 0.
And the waits every MAVSDK test shares: the latest value of a subscription
(:class:`Latest`, :func:`healthy`), an asynchronous call's final result (:class:`Finished`)."""

from __future__ import annotations

import subprocess
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from mavsdk import ComponentType, Configuration, Mavsdk, System
from sitl_util import REPO, free_udp_port, sitl_cmd, stop_process


@contextmanager
def mavsdk_sitl(tmp_path: Path, *sitl_args: str, discover_s: float = 20.0) -> Iterator[System]:
    """The SITL started with ``sitl_args`` (and its --mavlink to MAVSDK), and MAVSDK's
    system for it; the SITL's stderr goes to ``tmp_path / "sitl.err"``."""
    sock = free_udp_port()
    port = sock.getsockname()[1]
    sock.close()  # MAVSDK binds it (udpin); the SITL sends to it
    err = open(tmp_path / "sitl.err", "w")
    args = (*sitl_args, "--mavlink", f"udpout:127.0.0.1:{port}")
    proc = subprocess.Popen(sitl_cmd(*args), cwd=REPO, stdout=subprocess.DEVNULL, stderr=err)
    m = None
    try:
        m = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        assert m.add_any_connection(f"udpin://127.0.0.1:{port}") is not None
        system = m.first_autopilot(discover_s)
        assert system is not None, "MAVSDK did not discover the SITL autopilot"
        yield system
    finally:
        if m is not None:
            m.destroy()
        try:
            stop_process(proc)
        finally:
            err.close()
    assert proc.returncode == 0


class Latest:
    """Latest value of a MAVSDK subscription, and a wait for one satisfying ``pred``."""

    def __init__(self) -> None:
        self.value = None
        self.lock = threading.Condition()

    def __call__(self, value, _user_data=None) -> None:
        with self.lock:
            self.value = value
            self.lock.notify_all()

    def wait(self, pred, timeout_s: float, what: str):
        with self.lock:
            ok = self.lock.wait_for(lambda: self.value is not None and pred(self.value), timeout_s)
        assert ok, f"timed out waiting for {what}; last value {self.value}"
        return self.value


def healthy(tel, *streams: str, also: tuple[Callable, ...] = ()) -> list[Latest]:
    """A :class:`Latest` for each of ``tel``'s ``subscribe_<stream>`` and each subscribe
    function in ``also`` (another plugin's), returned once MAVSDK reports health all OK."""
    health = Latest()
    tel.subscribe_health_all_ok(health)
    out = []
    for subscribe in (*(getattr(tel, f"subscribe_{s}") for s in streams), *also):
        out.append(Latest())
        subscribe(out[-1])
    health.wait(bool, 20, "health all OK")
    return out


def has_fix(v) -> bool:
    """A position (or home) that is known: MAVSDK gives NaN before the first."""
    return v.latitude_deg == v.latitude_deg


class Finished:
    """The callback of a MAVSDK call that reports ``next_result`` until it ends; :meth:`wait`
    gives the final result."""

    def __init__(self, next_result) -> None:
        self.next_result = next_result
        self.results: list = []
        self.done = threading.Event()

    def __call__(self, res, _progress, _user_data) -> None:
        if res != self.next_result:
            self.results.append(res)
            self.done.set()

    def wait(self, timeout_s: float, what: str):
        assert self.done.wait(timeout_s), f"{what} did not finish"
        return self.results[0]
