"""The flight's logs when things go wrong: a full disk never ends in a traceback (the vehicle
is held, one clear message, exit 3, ``summary.json`` if it fits, else said so), and a flight
that never connected leaves ``summary.json`` saying why, not a header-only trajectory.
Flown on the in-process fake vehicle; the full disk is injected (tests/diskfull.py)."""

from __future__ import annotations

import csv
import io
import json
import socket
from pathlib import Path

import pytest
from diskfull import full_disk

from plume_common import resources
from plume_pilot.cli import main
from plume_pilot.flight import EventLog, fly_mission
from plume_pilot.mission import SAMPLE_FIELDS, load_mission
from plume_pilot.vehicle.fake import FakeVehicle

EXAMPLE = load_mission(resources.mission_file("example.yaml"))


def _fake() -> FakeVehicle:
    # No odour: the flight takes off and waits in the search until a rule ends it.
    return FakeVehicle(lambda t, ned: 0.0, lambda t, ned: (-1.0, 0.0))


def _csv_rows(path: Path) -> list[list[str]]:
    with open(path, newline="") as fh:
        return list(csv.reader(fh))


def test_a_full_disk_under_the_trajectory_holds_and_the_summary_says_so(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    disk = full_disk(monkeypatch, tmp_path, 6000, only={"trajectory.csv"})
    res = fly_mission(EXAMPLE, _fake(), tmp_path, quiet=True)
    assert disk.refused == ["trajectory.csv"]
    o = res.outcome
    assert (o.outcome, o.exit_code, o.action) == ("vehicle_error", 3, "hold")
    assert "No space left on device" in o.reason
    assert res.summary_written and res.log_errors and "trajectory.csv" in res.log_errors[0]
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["outcome"] == "vehicle_error" and s["log_errors"] == res.log_errors
    # What was written stays: the header and whole rows, then at most one cut row.
    rows = _csv_rows(tmp_path / "trajectory.csv")
    assert rows[0] == list(SAMPLE_FIELDS) and len(rows) > 2
    assert all(len(r) == len(SAMPLE_FIELDS) for r in rows[1:-1])


def test_a_disk_with_no_room_for_the_summary_either_is_reported(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    full_disk(monkeypatch, tmp_path, 6000)
    res = fly_mission(EXAMPLE, _fake(), tmp_path, quiet=True)
    assert res.outcome.exit_code == 3 and res.outcome.action == "hold"
    assert not res.summary_written
    assert any(e.startswith("summary.json: No space left on device") for e in res.log_errors)
    # Never a partial summary: none, and no temporary file left behind.
    assert sorted(p.name for p in tmp_path.iterdir()) == ["events.log", "trajectory.csv"]


def test_the_header_not_fitting_ends_before_take_off(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    full_disk(monkeypatch, tmp_path, 10, only={"trajectory.csv"})
    v = _fake()
    res = fly_mission(EXAMPLE, v, tmp_path, quiet=True)
    assert res.outcome.exit_code == 3 and res.summary["times_s"]["takeoff"] is None
    assert not v.armed or v.pos[2] > -0.1  # never flew without its log


def test_the_event_lines_are_logged_as_the_console_shows_them_and_when_quiet(tmp_path: Path) -> None:
    console = io.StringIO()  # not a terminal: the event lines only, no live status
    loud = fly_mission(EXAMPLE, _fake(), tmp_path / "loud", status_stream=console)
    lines = (tmp_path / "loud" / "events.log").read_text()
    assert lines == console.getvalue()
    assert lines.splitlines()[0].endswith("] connected: fake mode HOLD")
    assert f" END {loud.outcome.outcome}: {loud.outcome.reason}" in lines
    quiet = fly_mission(EXAMPLE, _fake(), tmp_path / "quiet", quiet=True)
    assert (tmp_path / "quiet" / "events.log").read_text() == lines
    assert quiet.outcome == loud.outcome and not quiet.log_errors


def test_a_full_disk_under_the_event_lines_does_not_end_the_flight_and_is_reported(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    whole = fly_mission(EXAMPLE, _fake(), tmp_path / "whole", quiet=True)
    disk = full_disk(monkeypatch, tmp_path / "full", 100, only={"events.log"})
    res = fly_mission(EXAMPLE, _fake(), tmp_path / "full", quiet=True)
    assert disk.refused == ["events.log"]
    # The lines are the flight's narrative, not its control: it flies on as it would have.
    assert res.outcome == whole.outcome and res.summary["samples"] == whole.summary["samples"]
    assert res.log_errors == ["events.log: No space left on device"]
    assert json.loads((tmp_path / "full" / "summary.json").read_text())["log_errors"] == res.log_errors
    kept = (tmp_path / "full" / "events.log").read_text()
    assert len(kept) == 100 and (tmp_path / "whole" / "events.log").read_text().startswith(kept)


def test_an_event_log_that_cannot_be_opened_is_kept_as_an_error_not_raised(tmp_path: Path) -> None:
    log = EventLog(tmp_path / "missing" / "events.log")
    log.line("[    0.01s] connected\n")  # the flight goes on
    log.close()
    assert log.error is not None and log.error.startswith("events.log: ")
    good = EventLog(tmp_path / "events.log")
    good.line("line\n")
    assert (tmp_path / "events.log").read_text() == "line\n"  # flushed as written
    good.close()
    assert good.error is None


class _FakeMavlink:
    """Stands in for MavlinkVehicle in ``plume-pilot fly``: the fake vehicle."""

    def __new__(cls, *args: object, **kwargs: object) -> FakeVehicle:  # type: ignore[misc]
        return _fake()


@pytest.mark.parametrize("only", [{"trajectory.csv"}, None])
def test_fly_on_a_full_disk_holds_exits_3_with_one_message(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture,
    only: set[str] | None,
) -> None:
    import plume_pilot.vehicle.mavlink as mavlink

    monkeypatch.setattr(mavlink, "MavlinkVehicle", _FakeMavlink)
    log = tmp_path / "log"
    full_disk(monkeypatch, tmp_path, 6000, only=only)
    rc = main(["fly", "--connect", "udpin:127.0.0.1:0", "--log", str(log), "--quiet"])
    cap = capsys.readouterr()
    assert rc == 3
    assert "Traceback" not in cap.err + cap.out
    assert "end action hold" in cap.out
    (line,) = [x for x in cap.err.splitlines() if x.startswith("plume-pilot fly: error:")]
    assert "No space left on device" in line and str(log) in line
    if only:
        assert "summary.json written" in line and (log / "summary.json").exists()
    else:
        assert "summary.json could not be written" in line and not (log / "summary.json").exists()


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]  # closed again: nothing listens there


@pytest.mark.parametrize("scheme", ["tcp", "udpin"])
def test_a_failed_connect_leaves_a_summary_saying_why(
    tmp_path: Path, capsys: pytest.CaptureFixture, scheme: str
) -> None:
    log = tmp_path / "log"
    url = f"{scheme}:127.0.0.1:{_closed_port()}"
    assert main(["fly", "--connect", url, "--log", str(log), "--timeout", "0.5", "--quiet"]) == 3
    assert "Traceback" not in capsys.readouterr().err
    s = json.loads((log / "summary.json").read_text())
    assert s["outcome"] == "no_connection" and s["exit_code"] == 3 and s["samples"] == 0
    assert url in s["reason"] and s["url"] == url
    # No trajectory of a flight that never started; the tlog (udp: the heartbeats sent while
    # waiting) is the record of the attempt.
    assert not (log / "trajectory.csv").exists()
    assert {p.name for p in log.iterdir()} <= {"summary.json", "flight.tlog"}


def test_fly_against_the_sitl_with_a_full_log_disk_holds_and_exits_3(
    sitl_factory, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
) -> None:
    # The first-hour report: a log directory on a 200 kB filesystem. The tlog fills it
    # within seconds of flight; the pilot holds, says so once and exits 3.
    from test_fly_sitl import DURATION_S, write_files

    sp, mp = write_files(tmp_path)
    sitl = sitl_factory(sp, duration_s=DURATION_S)
    log = tmp_path / "log"
    disk = full_disk(monkeypatch, log, 200_000)
    args = ["--connect", sitl.url, "--lockstep", "--mission", str(mp), "--log", str(log), "--quiet"]
    rc = main(["fly", *args])
    sitl.stop()
    cap = capsys.readouterr()
    assert rc == 3 and "Traceback" not in cap.err + cap.out, cap.err
    assert disk.refused and "end action hold" in cap.out
    (line,) = [x for x in cap.err.splitlines() if x.startswith("plume-pilot fly: error:")]
    assert "No space left on device" in line
    # Judged by the SITL's truth: the vehicle was left holding in the air (PX4: AUTO.LOITER).
    last = sitl.truth().states[-1]
    assert last["in_air"] and last["mode"] == "AUTO.LOITER", last
    assert not (log / "summary.json.tmp").exists()


def test_ctrl_c_while_connecting_is_in_the_summary(tmp_path: Path) -> None:
    class Interrupted(FakeVehicle):
        def connect(self, timeout_s: float = 10.0) -> None:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        fly_mission(
            EXAMPLE, Interrupted(lambda t, ned: 0.0, lambda t, ned: (-1.0, 0.0)), tmp_path, quiet=True
        )
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["outcome"] == "no_connection" and s["exit_code"] == 130
    assert s["reason"] == "interrupted while connecting (Ctrl-C)"
