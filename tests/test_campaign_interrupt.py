"""Interrupting a running campaign, with real processes: ``plume-pilot campaign`` in its own
session, its worker processes, and each worker's SITL subprocess. Once a flight is kept
(its part appears) the test interrupts it as a user would, Ctrl-C (SIGINT to the whole
process group) or ``kill`` (SIGTERM to the campaign process), and checks: exit 130, the
finished flights kept, no worker or SITL process left behind, and ``--resume`` completes
the campaign without flying the kept flights again."""

from __future__ import annotations

import csv
import functools
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

from sitl_util import procs_mentioning, wait_until

ROOT = Path(__file__).resolve().parents[1]
TIMEOUT_S = 180.0


_wait_for = functools.partial(wait_until, timeout_s=TIMEOUT_S)


def _start(args: list[str]) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "plume_pilot.cli", "campaign", *args],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )


def test_interrupt_keeps_finished_flights_leaves_no_process_and_resume_completes(tmp_path):
    camp = tmp_path / "c.yaml"
    camp.write_text(
        f"name: stop\nmission: {ROOT / 'missions/demo.yaml'}\nscenario: {ROOT / 'missions/sitl/demo.yaml'}\n"
        "grid: {autopilot: [px4, ardupilot]}\nflights: 6\nseed: 3\nmax_mission_time_s: 60\n"
        "ideal: false\nsitl: {mode: speed, speed: 4}\n"
    )
    out = tmp_path / "out"
    args = [str(camp), "--out", str(out), "--workers", "2"]
    parts = out / "parts"
    kept: dict[str, bytes] = {}
    # Six flights on two workers: each interrupted run stops a flight or two in, so when
    # one finishes there is always another to fly and a SITL for the signal to meet (with four,
    # the resumed run's last two could both end before the test saw a SITL, and it exited 0).

    for k, sig in enumerate((signal.SIGINT, signal.SIGTERM)):
        p = _start(args + (["--resume"] if k else []))
        try:
            n0 = len(kept)
            _wait_for(
                lambda n0=n0: parts.exists() and len(list(parts.glob("f*.json"))) > n0,
                "a finished flight",
                proc=p,
            )
            # A SITL subprocess is flying when the signal comes (its --scenario is in DIR).
            _wait_for(lambda: procs_mentioning(str(out / "flights")), "a SITL subprocess", proc=p)
            if sig == signal.SIGINT:
                os.killpg(p.pid, signal.SIGINT)  # Ctrl-C: the terminal signals the process group
            else:
                p.send_signal(signal.SIGTERM)
            _, err = p.communicate(timeout=60)
        finally:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
        assert p.returncode == 130, err
        assert "--resume completes the campaign" in err
        # Nothing of the campaign is left running: no worker, no SITL (their command lines
        # name the campaign's directory or a flight's scenario in it).
        _wait_for(
            lambda: not procs_mentioning(str(tmp_path)), "the campaign's processes to end", timeout_s=10.0
        )
        done = sorted(parts.glob("f*.json"))
        assert len(kept) < len(done) < 6
        for q in done:
            if q.name in kept:
                assert q.read_bytes() == kept[q.name]  # a kept flight is not flown again
            kept[q.name] = q.read_bytes()
        rows = list(csv.DictReader((out / "flights.csv").open()))
        assert sorted(r["flight"] for r in rows) == sorted(str(int(q.stem[1:])) for q in done)
        assert not (out / "summary.json").exists()

    p = _start(args + ["--resume"])
    _, err = p.communicate(timeout=TIMEOUT_S)
    assert p.returncode == 0, err
    for name, data in kept.items():
        assert (parts / name).read_bytes() == data
    rows = list(csv.DictReader((out / "flights.csv").open()))
    assert [r["flight"] for r in rows] == ["0", "1", "2", "3", "4", "5"]
    assert json.loads((out / "summary.json").read_text())["flights"] == 6
    assert not procs_mentioning(str(tmp_path))
