"""An ``--out`` that already holds a run is refused (exit 2, saying that ``--resume``
completes it and ``--force`` replaces it), never half-overwritten; ``--force`` removes the
old run's files first (only those: a user's own files stay), so a directory never mixes two
runs. An empty or absent ``--out`` is fine."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from experiment_util import TINY

import plume_pilot.campaign.run as campaign_run
from plume_common import resources
from plume_pilot.campaign import load_campaign
from plume_pilot.campaign.store import CampaignStore
from plume_pilot.cli import main

CAMPAIGN = str(resources.resolve("campaign/demo.yaml"))


def _tree(d: Path) -> dict[str, bytes]:
    return {str(p.relative_to(d)): p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


def _old_campaign(d: Path) -> None:
    """What a finished or interrupted 4-flight campaign leaves (1 flight done), a user's note beside."""
    (d / "parts").mkdir(parents=True)
    (d / "flights" / "f0000").mkdir(parents=True)
    (d / "manifest.json").write_text(json.dumps({"config_hash": "x", "campaign": "demo", "flights": 4}))
    (d / "parts" / "f0000.json").write_text("{}")
    (d / "flights" / "f0000" / "trajectory.csv").write_text("t_s\n")
    for name in ("config.json", "flights.csv", "summary.json", "summary.md", "outcome_map.png", "errors.png"):
        (d / name).write_text(name)
    (d / "notes.txt").write_text("mine")


@pytest.fixture
def flown(monkeypatch: pytest.MonkeyPatch) -> list[Path]:
    """run_campaign stood in for: the directories it was asked to fly into."""
    calls: list[Path] = []

    def fake(campaign, out, **kwargs):
        calls.append(Path(out))
        return Path(out)

    monkeypatch.setattr(campaign_run, "run_campaign", fake)
    return calls


def test_campaign_refuses_an_out_holding_a_run(tmp_path: Path, capsys, flown) -> None:
    d = tmp_path / "D"
    _old_campaign(d)
    before = _tree(d)
    assert main(["campaign", CAMPAIGN, "--flights", "4", "--out", str(d)]) == 2
    err = capsys.readouterr().err
    assert "--resume completes it" in err and "--force replaces it" in err
    assert "1 of 4 flights done" in err and str(d) in err and "Traceback" not in err
    assert not flown and _tree(d) == before  # nothing touched


def test_campaign_force_removes_the_old_runs_files_only(tmp_path: Path, flown) -> None:
    d = tmp_path / "D"
    _old_campaign(d)
    assert main(["campaign", CAMPAIGN, "--flights", "4", "--out", str(d), "--force"]) == 0
    assert flown == [d] and sorted(p.name for p in d.iterdir()) == ["notes.txt"]


def test_campaign_resume_and_force_exclude_each_other(tmp_path: Path, capsys, flown) -> None:
    d = tmp_path / "D"
    _old_campaign(d)
    assert main(["campaign", CAMPAIGN, "--out", str(d), "--resume", "--force"]) == 2
    assert "exclude each other" in capsys.readouterr().err and not flown


def test_campaign_empty_or_new_out_is_fine_and_resume_passes(tmp_path: Path, flown) -> None:
    (tmp_path / "empty").mkdir()
    for d in (tmp_path / "empty", tmp_path / "new" / "dir"):
        assert main(["campaign", CAMPAIGN, "--flights", "1", "--out", str(d)]) == 0
    old = tmp_path / "old"
    _old_campaign(old)
    assert main(["campaign", CAMPAIGN, "--flights", "4", "--out", str(old), "--resume"]) == 0
    assert flown == [tmp_path / "empty", tmp_path / "new" / "dir", old]


def test_files_of_a_runs_names_without_a_manifest_are_never_overwritten(
    tmp_path: Path, capsys, flown
) -> None:
    d = tmp_path / "D"
    d.mkdir()
    (d / "flights.csv").write_text("my own table")
    for extra in ([], ["--force"]):
        assert main(["campaign", CAMPAIGN, "--out", str(d), *extra]) == 2
        err = capsys.readouterr().err
        assert "flights.csv" in err and "no manifest.json" in err
    assert (d / "flights.csv").read_text() == "my own table" and not flown


def test_a_fresh_campaign_store_never_mixes_two_runs(tmp_path: Path) -> None:
    # The library's fresh run (what --force leads to) removes the old report too, not only
    # the parts: an interrupted re-run used to leave the old summary and figures beside an
    # empty flights.csv.
    d = tmp_path / "D"
    _old_campaign(d)
    c = load_campaign(resources.resolve("campaign/demo.yaml"), flights=2)
    store = CampaignStore(d, c, "lockstep")
    store.open(resume=False)
    store.close()
    assert sorted(p.name for p in d.iterdir()) == [
        "config.json",
        "flights",
        "flights.csv",
        "manifest.json",
        "notes.txt",
        "parts",
    ]
    assert not list((d / "parts").iterdir()) and not list((d / "flights").iterdir())


def _experiment(tmp_path: Path, *args: str) -> int:
    f = tmp_path / "tiny.yaml"
    f.write_text(TINY)
    return main(["experiment", str(f), "--workers", "1", *args])


def test_experiment_refuses_to_overwrite_a_run_and_force_replaces_it(tmp_path: Path, capsys) -> None:
    d = tmp_path / "run"
    assert _experiment(tmp_path, "--out", str(d)) == 0
    (d / "notes.txt").write_text("mine")
    (d / "success_vs_old_key.png").write_text("a figure of an earlier run")
    before = _tree(d)
    capsys.readouterr()
    assert _experiment(tmp_path, "--out", str(d), "--seed", "4") == 2
    err = capsys.readouterr().err
    assert "--resume completes it" in err and "--force replaces it" in err and "Traceback" not in err
    assert _tree(d) == before
    assert _experiment(tmp_path, "--out", str(d), "--seed", "4", "--force") == 0
    assert (d / "notes.txt").read_text() == "mine" and not (d / "success_vs_old_key.png").exists()
    assert json.loads((d / "summary.json").read_text())["seed"] == 4
    # --resume of the finished run is still allowed (nothing left to do).
    assert _experiment(tmp_path, "--out", str(d), "--seed", "4", "--resume") == 0


def test_several_experiments_refuse_an_out_holding_their_report(tmp_path: Path, capsys) -> None:
    d = tmp_path / "all"
    d.mkdir()
    (d / "REPRODUCTION.md").write_text("an earlier report")
    a, b = tmp_path / "a.yaml", tmp_path / "b.yaml"
    a.write_text(TINY.replace("name: tiny", "name: a"))
    b.write_text(TINY.replace("name: tiny", "name: b"))
    assert main(["experiment", str(a), str(b), "--out", str(d), "--workers", "1"]) == 2
    assert "REPRODUCTION.md" in capsys.readouterr().err
    assert main(["experiment", str(a), str(b), "--out", str(d), "--workers", "1", "--force"]) == 0
    assert "an earlier report" not in (d / "REPRODUCTION.md").read_text()
    assert main(["experiment", str(a), str(b), "--out", str(d), "--workers", "1"]) == 2
    err = capsys.readouterr().err
    assert "already holds an experiment run" in err and str(d / "a") in err
