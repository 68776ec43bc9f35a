"""Interrupting a running experiment, with a real process.

The experiment runs in a subprocess (a ``python -c`` driver calling ``run_experiment`` with
worker processes) in its own session. Once a batch has finished (its marker appears) the
test interrupts it as a user would: Ctrl-C (SIGINT to the whole process group, workers
included) or ``kill`` (SIGTERM to the process). It checks that the run stops without doing
the pending work, the finished batches are kept, no worker process survives it, and
``resume`` completes the run to the bytes of an uninterrupted one.
"""

from __future__ import annotations

import functools
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from sitl_util import wait_until

from plume_pilot.experiment import load_spec, run_experiment
from plume_pilot.running.progress import Progress
from plume_pilot.running.workers import RunInterrupted

SPEC = """\
name: interrupt
sweep:
  wind.turbulence_intensity: [0.3]
n_fields: 24
fliers_per_field: 6
radii_m: [0.25]
start: {x_min_m: 6.0, x_max_m: 9.0, y_half_width_m: 0.3}
time_limit_s: 25.0
fields_per_batch: 1
sample_paths: 2
seed: 11
"""

DRIVER = """
import sys
from plume_pilot.experiment import load_spec, run_experiment
from plume_pilot.running.progress import Progress
from plume_pilot.running.workers import RunInterrupted
spec, groups = load_spec(sys.argv[1])
try:
    run_experiment(spec, groups, sys.argv[2], workers=2)
except KeyboardInterrupt as e:
    print(f"interrupted: {e}", file=sys.stderr)
    sys.exit(130)
"""

TIMEOUT_S = 120.0


_wait_for = functools.partial(wait_until, timeout_s=TIMEOUT_S, poll_s=0.02)


def _children(pid: int) -> set[int]:
    """Processes whose parent is ``pid`` (Linux /proc)."""
    out = set()
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        # pid (comm) state ppid ...: comm may hold spaces, so split after the last ')'.
        if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
            out.add(int(d.name))
    return out


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


@pytest.fixture(scope="module")
def spec_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    p = tmp_path_factory.mktemp("interrupt") / "interrupt.yaml"
    p.write_text(SPEC)
    return p


@pytest.fixture(scope="module")
def uninterrupted(spec_file: Path) -> Path:
    spec, groups = load_spec(spec_file)
    return run_experiment(spec, groups, spec_file.parent / "whole", workers=2)


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")
@pytest.mark.parametrize(
    ("sig", "to_group"),
    [(signal.SIGINT, True), (signal.SIGTERM, False)],
    ids=["ctrl-c-SIGINT-to-group", "kill-SIGTERM-to-process"],
)
def test_interrupt_keeps_finished_batches_stops_workers_and_resumes(
    tmp_path: Path, spec_file: Path, uninterrupted: Path, sig: signal.Signals, to_group: bool
) -> None:
    out = tmp_path / "run"
    parts = out / "parts"
    err_path = tmp_path / "stderr.txt"
    # stderr to a file, not a pipe: an orphaned worker would hold a pipe open.
    with open(err_path, "w") as err_fh:
        proc = subprocess.Popen(
            [sys.executable, "-c", DRIVER, str(spec_file), str(out)],
            stdout=subprocess.DEVNULL,
            stderr=err_fh,
            start_new_session=True,
        )
    workers: set[int] = set()
    try:
        _wait_for(lambda: parts.exists() and any(parts.glob("*.done")), "a finished batch")
        workers = _children(proc.pid)
        assert len(workers) >= 2, "expected the run's worker processes"
        seen = {p.name for p in parts.glob("*.done")}
        if to_group:
            os.killpg(proc.pid, sig)
        else:
            proc.send_signal(sig)
        proc.wait(timeout=TIMEOUT_S)
        err = err_path.read_text()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for pid in workers:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
    # Stopped by the interruption (the driver maps it to 130), with a message.
    assert proc.returncode == 130, err
    assert "interrupted" in err
    # No worker outlives the run (an orphan would be re-parented and keep computing).
    _wait_for(lambda: not any(_alive(p) for p in workers), "the workers to exit", timeout_s=10.0)
    # Every batch finished before the signal is kept, and the pending work was cancelled,
    # not run to the end.
    kept = {p.name for p in parts.glob("*.done")}
    assert seen <= kept
    assert len(kept) < 24 and not (out / "summary.json").exists()
    rows = (out / "flights.csv").read_text().splitlines()
    # Six fliers per batch, each with its straight-upwind baseline twin.
    assert len(rows) == 1 + 2 * 6 * len(kept)
    # Resume completes the run to the bytes of an uninterrupted one.
    spec, groups = load_spec(spec_file)
    run_experiment(spec, groups, out, workers=2, resume=True)
    assert (out / "flights.csv").read_bytes() == (uninterrupted / "flights.csv").read_bytes()
    a, b = (json.loads((d / "summary.json").read_text()) for d in (out, uninterrupted))
    for s in (a, b):
        s.pop("wall_time_s")
        s.pop("compute_s")
    assert a == b
    for name in ("table1.csv", "fig5_success_vs_ti.csv", "fig4_paths.csv"):
        assert (out / name).read_bytes() == (uninterrupted / name).read_bytes()


class _SignalAt(Progress):
    """Progress that interrupts its own process (as Ctrl-C would) once ``at`` flights are done."""

    def __init__(self, total: int, at: int) -> None:
        super().__init__(total, stream=open(os.devnull, "w"))  # noqa: SIM115
        self.at = at

    def update(self, n: int, force: bool = False) -> None:
        super().update(n, force)
        if self.done >= self.at:
            os.kill(os.getpid(), signal.SIGINT)


def test_interrupt_in_process_without_workers_keeps_batches_and_resumes(
    tmp_path: Path, spec_file: Path, uninterrupted: Path
) -> None:
    spec, groups = load_spec(spec_file)
    out = tmp_path / "serial"
    # A process started in the background of a non-interactive shell inherits SIGINT ignored:
    # the run must restore whatever it found, not the interpreter's default.
    before = signal.getsignal(signal.SIGINT)
    # Interrupted as the second batch (flights 13-24: six fliers and their baseline twins)
    # reports its last flights.
    prog = _SignalAt(2 * 24 * 6, at=24)
    with pytest.raises(RunInterrupted) as e:
        run_experiment(spec, groups, out, workers=1, progress=prog)
    prog.stream.close()
    assert e.value.signum == signal.SIGINT and "resume" in str(e.value)
    assert isinstance(e.value, KeyboardInterrupt)  # what a CLI maps to exit 130
    # The first batch is kept; the second, interrupted before it was stored, is not, nor
    # anything after it; the handlers are restored afterwards.
    assert sorted(p.name for p in (out / "parts").glob("*.done")) == ["b0000.done"]
    assert len((out / "flights.csv").read_text().splitlines()) == 1 + 2 * 6
    assert not (out / "summary.json").exists()
    assert signal.getsignal(signal.SIGINT) is before
    run_experiment(spec, groups, out, workers=1, resume=True)
    assert (out / "flights.csv").read_bytes() == (uninterrupted / "flights.csv").read_bytes()
