"""``experiment`` and ``campaign`` on a full disk (ENOSPC injected, tests/diskfull.py): a
clear message, exit 3, never a traceback; every batch or flight finished before the disk
filled is kept whole, no temporary file is left, and ``--resume`` (once there is room)
completes the run to the same bytes as a run that never failed."""

from __future__ import annotations

import errno
import io
import json
import os
from pathlib import Path

import pytest
from diskfull import full_disk
from experiment_util import TINY

import plume_pilot.campaign.run as campaign_run
from plume_common import resources
from plume_pilot.campaign import load_campaign
from plume_pilot.campaign.store import _FULL_EXTRA, _MEASURES, KINDS, kinds
from plume_pilot.cli import main


def _experiment(tmp_path: Path, out: Path, *args: str) -> int:
    f = tmp_path / "tiny.yaml"
    f.write_text(TINY)
    return main(["experiment", str(f), "--out", str(out), "--workers", "1", *args])


def _tmp_files(d: Path) -> list[Path]:
    return [p for p in d.rglob("*.tmp")]


@pytest.fixture(scope="module")
def clean(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("clean")
    assert _experiment(d, d / "run") == 0
    return d / "run"


# ~3 kB of manifest, config and header, then ~1.8 kB per batch, then the report (~250 kB):
# the disk fills in the second batch, or in the report.
@pytest.mark.parametrize("free_bytes,batches_kept", [(5500, 1), (9000, 2)])
def test_experiment_on_a_full_disk_exits_3_keeps_its_batches_and_resumes(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture,
    clean: Path,
    free_bytes: int,
    batches_kept: int,
) -> None:
    out = tmp_path / "run"
    disk = full_disk(monkeypatch, out, free_bytes)
    assert _experiment(tmp_path, out) == 3
    err = capsys.readouterr().err
    assert disk.refused and "Traceback" not in err
    (line,) = [x for x in err.splitlines() if x.startswith("plume-pilot experiment: error:")]
    assert "No space left on device" in line and "--resume" in line
    done = sorted(p.name for p in (out / "parts").glob("*.done"))
    assert len(done) == batches_kept and not _tmp_files(out)
    for d in done:  # each kept batch whole: its marker and rows
        json.loads((out / "parts" / d).read_text())
        b = d.removesuffix(".done")
        assert (out / "parts" / f"{b}.csv").read_bytes() == (clean / "parts" / f"{b}.csv").read_bytes()
    monkeypatch.undo()  # room again
    assert _experiment(tmp_path, out, "--resume") == 0
    assert (out / "flights.csv").read_bytes() == (clean / "flights.csv").read_bytes()
    assert (out / "summary.json").is_file() and (out / "REPRODUCTION.md").is_file()


def test_campaign_on_a_full_disk_exits_3_naming_the_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
) -> None:
    out = tmp_path / "D"
    where = str(out / "parts" / "f0001.json.tmp")

    def full(*_a: object, **_kw: object) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), where)

    monkeypatch.setattr(campaign_run, "run_campaign", full)
    rc = main(["campaign", str(resources.resolve("campaign/demo.yaml")), "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 3 and "Traceback" not in err
    assert where in err and "No space left on device" in err and "--resume" in err


def _record_full(flight, *_a: object) -> dict:
    rec = {m: 0.0 for m in (*_MEASURES, *_FULL_EXTRA)}
    rec.update(outcome="arrived", arrival="correct", failsafes=[], error="", success={})
    return rec


def test_campaign_stops_at_a_flight_whose_logs_did_not_fit_keeping_the_others(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def fly(flight, d, *a):
        if flight.index == 1:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(d / "trajectory.csv"))
        return _record_full(flight)

    monkeypatch.setattr(campaign_run, "fly_full_loop", fly)
    monkeypatch.setattr(campaign_run, "fly_ideal", lambda *a, **k: _record_full(None))
    c = load_campaign(resources.resolve("campaign/demo.yaml"), flights=3)
    out = tmp_path / "D"
    with pytest.raises(OSError) as e:
        campaign_run.run_campaign(c, out, workers=1, stream=io.StringIO(), make_report=False)
    assert e.value.errno == errno.ENOSPC and "flight 1" in str(e.value)
    assert sorted(p.name for p in (out / "parts").iterdir()) == ["f0000.json"]  # flight 2 never started
    rows = (out / "flights.csv").read_text().splitlines()
    assert len(rows) == 2 and rows[1].startswith("0,")
    assert set(kinds(c)) <= set(json.loads((out / "parts" / "f0000.json").read_text()))


def test_campaign_store_on_a_full_disk_keeps_the_parts_it_wrote(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from plume_pilot.campaign.store import CampaignStore

    c = load_campaign(resources.resolve("campaign/demo.yaml"), flights=2)
    out = tmp_path / "D"
    store = CampaignStore(out, c, "lockstep")
    store.open(resume=False)
    rec = {"flight": 0, "seed": 1, "cell": {}, "autopilot": "px4", "sitl_mode": "lockstep"}
    rec.update({k: _record_full(None) for k in KINDS})
    store.add(rec)
    full_disk(monkeypatch, out, 100)
    with pytest.raises(OSError):
        store.add({**rec, "flight": 1})
    store.close()  # never raises, though its last row did not fit
    assert not _tmp_files(out) and [p.name for p in (out / "parts").iterdir()] == ["f0000.json"]
    monkeypatch.undo()
    store = CampaignStore(out, c, "lockstep")
    store.open(resume=True)
    store.close()
    assert store.finished() == {0} and len((out / "flights.csv").read_text().splitlines()) == 2


def test_plume_stats_on_a_full_disk_exits_3(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture
) -> None:
    out = tmp_path / "stats"
    full_disk(monkeypatch, out, 100)
    assert _experiment(tmp_path, out, "--plume-stats") == 3
    err = capsys.readouterr().err
    assert "No space left on device" in err and "--resume" not in err and "Traceback" not in err
