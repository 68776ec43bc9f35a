"""missions/example_script.py logs exactly as ``plume-pilot fly`` does: the same three files
(flight.tlog, trajectory.csv, summary.json) with the same columns and keys, through the same
call. Both fly against a lockstep SITL of the same world (the ``sitl_factory`` fixture)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

from pymavlink import mavutil
from script_util import load_script
from test_fly_sitl import DURATION_S, write_files

from plume_pilot.cli import main
from plume_pilot.mission import SAMPLE_FIELDS


def _script():
    return load_script("missions/example_script.py", "example_script")


def _logs(d: Path) -> tuple[list[str], list[str], dict, set[str]]:
    with open(d / "trajectory.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    summary = json.loads((d / "summary.json").read_text())
    tlog = mavutil.mavlink_connection(str(d / "flight.tlog"))
    types = set()
    while (m := tlog.recv_match()) is not None:
        types.add(m.get_type())
    tlog.close()
    return rows[0], rows[1:], summary, types


def test_a_scripted_mission_logs_as_fly_does(sitl_factory, tmp_path: Path, capsys) -> None:
    sp, mp = write_files(tmp_path)
    logs = {}
    for face in ("fly", "script"):
        sitl = sitl_factory(sp, seed=1, duration_s=DURATION_S)
        d = tmp_path / face
        args = ["--connect", sitl.url, "--lockstep", "--mission", str(mp), "--log", str(d), "--quiet"]
        rc = main(["fly", *args]) if face == "fly" else _script().main(args)
        sitl.stop()
        out = capsys.readouterr().out
        assert f"logs in {d}" in out, out
        assert rc in (0, 1), out
        names = {p.name for p in d.iterdir()}
        assert names == {"flight.tlog", "trajectory.csv", "events.log", "summary.json"}
        logs[face] = _logs(d)
    (fh, frows, fsum, ftypes), (sh, srows, ssum, stypes) = logs["fly"], logs["script"]
    assert sh == fh == list(SAMPLE_FIELDS) and len(srows) > 50
    assert set(ssum) == set(fsum) and ssum["samples"] == len(srows) and fsum["samples"] == len(frows)
    assert ssum["outcome"] in ("arrived", "plume_lost", "max_time")
    # The tlog has what the autopilot sent and what the pilot commanded, as fly's does.
    for types in (ftypes, stypes):
        assert {"HEARTBEAT", "LOCAL_POSITION_NED", "SET_POSITION_TARGET_LOCAL_NED", "COMMAND_LONG"} <= types
