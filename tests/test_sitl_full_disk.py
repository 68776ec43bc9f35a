"""The SITL on a full disk: its truth file and its log (stdout/stderr, a file when the
harness starts it) may fill up; the simulation runs on for the pilot, what was written is
kept, one clear message (where one can still be written) and exit 3, never a traceback."""

from __future__ import annotations

import errno
import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from diskfull import full_disk

from plume_pilot.cli import main
from sim.sitl.io_loop import TruthWriter
from sim.sitl.process import ROOT


class _Full:
    """A text file that takes ``n`` characters, then fails like a full disk."""

    def __init__(self, n: int) -> None:
        self.n, self.text = n, ""

    def write(self, s: str) -> int:
        if len(self.text) + len(s) > self.n:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self.text += s
        return len(s)

    def flush(self) -> None:
        pass


def test_the_truth_writer_stops_at_a_full_disk_and_never_raises() -> None:
    told = []
    fh = _Full(200)
    w = TruthWriter(fh, on_error=told.append)
    for i in range(20):
        w({"type": "state", "t_s": float(i), "x": [1.0, 2.0]})
    assert w.error is not None and w.error.errno == errno.ENOSPC and told == [w.error]
    lines = fh.text.splitlines()
    assert len(lines) == w.records > 0 and [json.loads(x)["t_s"] for x in lines] == list(range(w.records))


def _sink_port() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    return s


def test_sitl_with_its_truth_file_on_a_full_disk_exits_3_keeping_the_records(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
) -> None:
    truth = tmp_path / "truth.jsonl"
    full_disk(monkeypatch, tmp_path, 1000)
    with _sink_port() as client:  # someone to send to: the link itself stays healthy
        url = f"udpout:127.0.0.1:{client.getsockname()[1]}"
        rc = main(["sitl", "--speed", "50", "--duration", "2", "--truth", str(truth), "--mavlink", url])
    cap = capsys.readouterr()
    assert rc == 3 and "Traceback" not in cap.err
    errs = [x for x in cap.err.splitlines() if "error:" in x]
    assert errs and all(f"--truth {truth}" in x for x in errs) and "No space left on device" in errs[0]
    # The simulation ran on to its end (the summary line), and the whole records stay.
    assert json.loads(cap.out.splitlines()[-1])["t_s"] == pytest.approx(2.0)
    lines = truth.read_text().splitlines()
    assert len(lines) >= 2 and all(json.loads(x)["type"] for x in lines[:-1])


def test_sitl_with_its_log_on_a_full_device_runs_to_the_end_and_exits_3(tmp_path: Path) -> None:
    # /dev/full: every write fails with ENOSPC, as the SITL's log file on a full disk does
    # (the harness sends its stdout and stderr there); no root, no small filesystem needed.
    if not os.path.exists("/dev/full"):
        pytest.skip("needs /dev/full (Linux)")
    truth = tmp_path / "truth.jsonl"
    with _sink_port() as client, open("/dev/full", "w") as full:
        url = f"udpout:127.0.0.1:{client.getsockname()[1]}"
        cmd = [sys.executable, "-m", "plume_pilot.cli", "sitl", "--speed", "50", "--duration", "2"]
        p = subprocess.run(
            [*cmd, "--truth", str(truth), "--mavlink", url], stdout=full, stderr=full, cwd=ROOT, timeout=120
        )
    assert p.returncode == 3  # not 1 (a traceback) nor 120 (the exit's flush)
    records = [json.loads(x) for x in truth.read_text().splitlines()]
    assert records[-1]["type"] == "final" and records[-1]["t_s"] == pytest.approx(2.0)
