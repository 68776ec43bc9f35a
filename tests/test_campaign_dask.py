"""Campaigns on a real Dask cluster (a scheduler and two single-threaded workers on loopback,
started and stopped here): the same flights give the same flights.csv and summary.json as a
local run, but for the wall-clock fields, with every flight's logs brought back; an
interruption keeps the finished flights, stops the flights running on the workers (their
child processes and SITLs) and ``--resume`` on the cluster completes the campaign; a bad
``--scheduler`` is exit 2 naming it."""

from __future__ import annotations

import csv
import functools
import io
import json
import os
import signal
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

import dask_cluster
import pytest

distributed = pytest.importorskip("distributed")
from sitl_util import procs_mentioning, wait_until  # noqa: E402

from plume_pilot.campaign import load_campaign  # noqa: E402
from plume_pilot.campaign.run import run_campaign  # noqa: E402
from plume_pilot.cli import main  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TIMEOUT_S = 180.0
FLIGHTS = 4
# Lockstep (the default) makes a seeded flight the same flight whatever the load.
CAMPAIGN = (
    f"name: dask\nmission: {ROOT / 'missions/demo.yaml'}\nscenario: {ROOT / 'missions/sitl/demo.yaml'}\n"
    f"grid: {{autopilot: [px4, ardupilot]}}\nflights: {FLIGHTS}\nseed: 21\nmax_mission_time_s: 30\n"
)
# What depends on the wall clock: each flight's wall time, and the summary's sums of them.
WALL_COLUMNS = {"wall_s"}
WALL_SUMMARY = {"wall_s_per_flight", "flights_wall_s_total", "invocation_wall_s"}
# Flight logs that are the same bytes wherever the flight ran (sitl.log names its port,
# summary.json and truth.jsonl their wall times).
SAME_LOGS = ("scenario.yaml", "trajectory.csv")


@pytest.fixture(scope="module")
def worker_tmp(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The workers' TMPDIR: their flights' child processes and SITLs name it."""
    return tmp_path_factory.mktemp("worker_tmp")


@pytest.fixture(scope="module")
def cluster(tmp_path_factory: pytest.TempPathFactory, worker_tmp: Path) -> Iterator[str]:
    with dask_cluster.cluster(
        tmp_path_factory.mktemp("dask"), workers=2, env={"TMPDIR": str(worker_tmp)}
    ) as addr:
        yield addr


@pytest.fixture(scope="module")
def campaign_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    f = tmp_path_factory.mktemp("campaign") / "dask.yaml"
    f.write_text(CAMPAIGN)
    return f


@pytest.fixture(scope="module")
def local_run(tmp_path_factory: pytest.TempPathFactory, campaign_file: Path) -> Path:
    out = tmp_path_factory.mktemp("local") / "out"
    return run_campaign(load_campaign(campaign_file), out, workers=2, stream=io.StringIO())


def _rows(d: Path) -> list[dict]:
    return [
        {k: v for k, v in r.items() if k not in WALL_COLUMNS}
        for r in csv.DictReader((d / "flights.csv").open())
    ]


def _summary(d: Path) -> dict:
    s = json.loads((d / "summary.json").read_text())
    return {k: v for k, v in s.items() if k not in WALL_SUMMARY}


def _sitls_in(d: Path) -> list[int]:
    out = []
    for q in procs_mentioning(str(d)):
        try:
            if b"sitl" in Path(f"/proc/{q}/cmdline").read_bytes():
                out.append(q)
        except OSError:
            pass
    return out


_wait_for = functools.partial(wait_until, timeout_s=TIMEOUT_S)


def test_the_cluster_flies_the_local_results(
    cluster: str, local_run: Path, campaign_file: Path, tmp_path: Path, capsys
) -> None:
    out = tmp_path / "d"
    assert main(["campaign", str(campaign_file), "--out", str(out), "--scheduler", cluster]) == 0
    err = capsys.readouterr().err
    assert f"Dask scheduler {cluster} (2 workers)" in err
    assert sum(line.startswith("[") and "seed" in line for line in err.splitlines()) == FLIGHTS
    assert _rows(out) == _rows(local_run)
    assert _summary(out) == _summary(local_run)
    assert _summary(out)["flights"] == FLIGHTS
    # The wall-clock fields are there, measured on the workers.
    assert all(float(r["wall_s"]) > 0 for r in csv.DictReader((out / "flights.csv").open()))
    for i in range(FLIGHTS):
        here, there = local_run / "flights" / f"f{i:04d}", out / "flights" / f"f{i:04d}"
        assert sorted(p.name for p in there.iterdir()) == sorted(p.name for p in here.iterdir())
        for name in SAME_LOGS:
            assert (there / name).read_bytes() == (here / name).read_bytes()


def test_interrupt_keeps_finished_flights_stops_the_workers_flights_and_resume_completes(
    cluster: str, local_run: Path, campaign_file: Path, worker_tmp: Path, tmp_path: Path
) -> None:
    out = tmp_path / "out"
    parts = out / "parts"
    args = [sys.executable, "-m", "plume_pilot.cli", "campaign", str(campaign_file), "--out", str(out)]
    args += ["--scheduler", cluster]
    p = subprocess.Popen(args, cwd=ROOT, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        _wait_for(lambda: parts.exists() and any(parts.glob("f*.json")), "a finished flight", proc=p)
        # A flight is still flying on a worker (its SITL's scenario is in the workers' TMPDIR).
        _wait_for(lambda: _sitls_in(worker_tmp), "a SITL on a worker", proc=p)
        os.killpg(p.pid, signal.SIGINT)  # Ctrl-C
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    assert p.returncode == 130, err
    assert "--resume completes the campaign" in err
    kept = {q.name: q.read_bytes() for q in parts.glob("f*.json")}
    assert 1 <= len(kept) < FLIGHTS
    assert not (out / "summary.json").exists()
    # The flights still running on the workers are stopped: their processes end well before
    # the flights would have (no process of the workers' flights is left).
    _wait_for(lambda: not procs_mentioning(str(worker_tmp)), "the workers' flights to stop", timeout_s=30.0)
    assert main(["campaign", str(campaign_file), "--out", str(out), "--resume", "--scheduler", cluster]) == 0
    for name, data in kept.items():
        assert (parts / name).read_bytes() == data  # a kept flight is not flown again
    assert _rows(out) == _rows(local_run)
    assert _summary(out) == _summary(local_run)


def _kill_worker_once(marker: str, victim: int, flight, flight_dir: str, *rest, on_progress=None) -> dict:
    """In the flight's child process: the first time flight ``victim`` comes, kill the worker
    (this child's parent) as a lost machine would; this child then dies with it."""
    from plume_pilot.campaign.run import flight_task

    if flight.index == victim and not os.path.exists(marker):
        Path(marker).write_text(str(os.getppid()))
        os.kill(os.getppid(), signal.SIGKILL)
        signal.pause()
    return flight_task(flight, flight_dir, *rest)


def test_a_lost_worker_costs_only_its_flight(
    cluster: str, local_run: Path, campaign_file: Path, tmp_path: Path, monkeypatch
) -> None:
    import functools

    from plume_pilot.campaign import run
    from plume_pilot.running.dask_backend import DaskBackend

    marker = tmp_path / "killed"
    monkeypatch.setattr(run, "flight_task", functools.partial(_kill_worker_once, str(marker), 1))
    out = tmp_path / "d"
    with DaskBackend(cluster) as b:
        run_campaign(load_campaign(campaign_file), out, backend=b, stream=io.StringIO())
        assert marker.exists()  # the worker was killed, and its flight flown again elsewhere
        b.client.wait_for_workers(2, timeout=dask_cluster.START_TIMEOUT_S)
    assert _rows(out) == _rows(local_run)
    assert _summary(out) == _summary(local_run)


@pytest.mark.parametrize("addr", ["foo", "tcp://127.0.0.1:notaport", "udp://127.0.0.1:8786", "closed"])
def test_a_bad_scheduler_is_exit_2_naming_it(campaign_file: Path, tmp_path: Path, addr: str, capsys) -> None:
    if addr == "closed":
        addr = f"tcp://127.0.0.1:{dask_cluster.free_port()}"  # nothing listens there
    out = tmp_path / "d"
    assert main(["campaign", str(campaign_file), "--out", str(out), "--scheduler", addr]) == 2
    err = capsys.readouterr().err
    assert "--scheduler" in err and addr in err
    assert "Traceback" not in err
    assert not out.exists()  # nothing started


def test_workers_and_scheduler_exclude_each_other(campaign_file: Path, tmp_path: Path, capsys) -> None:
    argv = ["campaign", str(campaign_file), "--out", str(tmp_path / "d"), "--workers", "2"]
    assert main([*argv, "--scheduler", "tcp://127.0.0.1:8786"]) == 2
    assert "--workers and --scheduler" in capsys.readouterr().err


def test_without_distributed_the_scheduler_says_how_to_install_it(
    campaign_file: Path, tmp_path: Path, monkeypatch, capsys
) -> None:
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    argv = ["campaign", str(campaign_file), "--out", str(tmp_path / "d")]
    assert main([*argv, "--scheduler", "tcp://127.0.0.1:8786"]) == 2
    assert "pip install 'plume-pilot[dask]'" in capsys.readouterr().err


def _block(x: object, logs: str, started: str) -> None:
    """A flight that never ends by itself (in the child process)."""
    Path(started).write_text(str(os.getpid()))
    signal.pause()


class _Stop:
    """A stop event that is set once ``cond()`` holds."""

    def __init__(self, cond) -> None:
        self.cond = cond

    def is_set(self) -> bool:
        return self.cond()


def test_a_stopped_run_kills_the_flight_process_on_the_worker(tmp_path: Path, monkeypatch) -> None:
    from plume_pilot.campaign import dask as campaign_dask

    started = tmp_path / "started"
    monkeypatch.setattr(campaign_dask, "_stop_event", lambda name: _Stop(started.exists))
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(Path(__file__).parent), *sys.path]))
    raised: list[BaseException] = []

    def fly() -> None:
        try:
            campaign_dask.fly_on_worker("stop", _block, (None, "unused", str(started)))
        except BaseException as e:  # noqa: BLE001 - the test looks at it
            raised.append(e)

    t = threading.Thread(target=fly, daemon=True)
    t.start()
    t.join(30.0)
    pid = int(started.read_text()) if started.exists() else None
    try:
        assert not t.is_alive(), "the stopped flight did not end"
        assert len(raised) == 1 and isinstance(raised[0], campaign_dask.FlightStopped), raised
        assert pid is not None and _state(pid) in ("gone", "Z")  # killed and reaped
    finally:
        if pid is not None and _state(pid) not in ("gone", "Z"):
            os.kill(pid, signal.SIGKILL)


def _state(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2]
    except OSError:
        return "gone"
