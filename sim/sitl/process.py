"""The bundled SITL as a child process, and its truth file read back.

The harness the demo, the fly bench and the end-to-end tests start the SITL with. It runs
the SITL's own command line (``python -m sim.sitl``); ``command`` replaces that front end
if needed.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

# The directory holding the ``sim`` package: from a source checkout the child finds the
# packages there even when nothing is installed.
ROOT = Path(__file__).resolve().parents[2]

# ``python -m sim.sitl``: the SITL's own command line (sim.sitl.cli).
SITL_COMMAND: tuple[str, ...] = (sys.executable, "-m", "sim.sitl")


class SitlProcess:
    """The bundled SITL as a subprocess sending to ``udpout:127.0.0.1:port`` (or on ``url``).
    Stopped with SIGINT on exit (it then writes its final truth record), killed if it does
    not stop. ``lockstep`` replaces ``speed``: sim time advances as the client echoes it.
    ``port_file``: the SITL writes the local UDP port of its link there once it is bound
    (for ``url="udpin:127.0.0.1:0"``; see :meth:`wait_port`).

    Paths are made absolute: the child runs from :data:`ROOT`, not the caller's directory."""

    def __init__(
        self,
        scenario: str | Path,
        port: int | None = None,
        *,
        url: str | None = None,
        lockstep: bool = False,
        lead_ms: int | None = None,
        idle_s: float | None = None,
        port_file: str | Path | None = None,
        speed: float = 10.0,
        autopilot: str = "px4",
        seed: int = 0,
        truth: str | Path | None = None,
        duration_s: float | None = None,
        log: str | Path | None = None,
        signing_key: str | None = None,
        anemometer: str | None = None,
        command: Sequence[str] = SITL_COMMAND,
    ) -> None:
        if (port is None) == (url is None):
            raise ValueError("SitlProcess: give exactly one of port and url")
        self.cmd = [
            *command,
            "--scenario",
            str(Path(scenario).resolve()),
            "--autopilot",
            autopilot,
            "--mavlink",
            url if url is not None else f"udpout:127.0.0.1:{port}",
            *(["--lockstep"] if lockstep else ["--speed", str(speed)]),
            "--seed",
            str(seed),
        ]
        if lead_ms is not None:
            self.cmd += ["--lockstep-lead-ms", str(int(lead_ms))]
        if idle_s is not None:
            self.cmd += ["--lockstep-idle-s", repr(float(idle_s))]
        self.port_file = Path(port_file).resolve() if port_file is not None else None
        if self.port_file is not None:
            self.cmd += ["--port-file", str(self.port_file)]
        if truth is not None:
            self.cmd += ["--truth", str(Path(truth).resolve())]
        if duration_s is not None:
            self.cmd += ["--duration", str(duration_s)]
        if signing_key is not None:  # as --signing-key takes it: 64 hex digits or a passphrase
            self.cmd += ["--signing-key", signing_key]
        if anemometer is not None:  # the onboard anemometer's companion port, udp:HOST:PORT
            self.cmd += ["--anemometer", anemometer]
        self.log = Path(log).resolve() if log else None
        self.proc: subprocess.Popen | None = None
        self.returncode: int | None = None
        self._exited = threading.Event()  # a wait that no one sets: an interruptible sleep

    def __enter__(self) -> SitlProcess:
        if self.port_file is not None:
            self.port_file.unlink(missing_ok=True)  # a stale number is not this SITL's port
        out = open(self.log, "w") if self.log else subprocess.DEVNULL  # noqa: SIM115 - closed below
        try:
            self.proc = subprocess.Popen(
                self.cmd,
                stdout=out,
                stderr=subprocess.STDOUT if self.log else out,
                cwd=ROOT,
                start_new_session=True,
            )
        finally:
            if not isinstance(out, int):  # DEVNULL is an int
                out.close()
        return self

    def wait_port(self, timeout_s: float = 30.0, poll_s: float = 0.02) -> int:
        """The port the SITL bound (read from ``port_file``), waiting for it up to
        ``timeout_s``; RuntimeError if the SITL exits first or the time runs out."""
        if self.port_file is None or self.proc is None:
            raise RuntimeError("SitlProcess.wait_port: start the process with a port_file first")
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                text = self.port_file.read_text().strip()
            except OSError:
                text = ""
            if text.isdigit():
                return int(text)
            if self.proc.poll() is not None:
                rc = self.proc.returncode
                raise RuntimeError(f"SITL exited ({rc}) before binding its port: {self.cmd}")
            if time.monotonic() > deadline:
                raise RuntimeError(f"SITL did not bind its port within {timeout_s:g}s: {self.cmd}")
            self._exited.wait(poll_s)

    def stop(self, timeout_s: float = 10.0) -> int | None:
        p = self.proc
        if p is None or self.returncode is not None:
            return self.returncode
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
            try:
                p.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        self.returncode = p.returncode
        return self.returncode

    def __exit__(self, *exc: object) -> None:
        self.stop()


def read_truth(path: Path) -> tuple[list[dict], list[dict], dict | None]:
    """(state records, event records, final record) of a SITL truth file; lines that do not
    parse (a record cut by a kill) are skipped."""
    states: list[dict] = []
    events: list[dict] = []
    final = None
    if not path.exists():
        return states, events, final
    for line in path.read_text().splitlines():
        if not line.strip():
            continue
        try:
            r = json.loads(line)
        except json.JSONDecodeError:
            continue
        if r.get("type") == "state":
            states.append(r)
        elif r.get("type") == "event":
            events.append(r)
        elif r.get("type") == "final":
            final = r
    return states, events, final
