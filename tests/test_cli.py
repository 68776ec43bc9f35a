"""The command line as a whole: the bare command, help text and defaults on every face."""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import pytest

from plume_pilot.cli import build_parser, main


def _faces() -> dict[str, argparse.ArgumentParser]:
    """Every face's parser; the sitl face hands its arguments to the SITL's own."""
    from sim.sitl.cli import build_parser as sitl_parser

    (sub,) = [a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)]
    return {**sub.choices, "sitl": sitl_parser("plume-pilot sitl")}


def test_bare_command_prints_help_and_exits_0(capsys: pytest.CaptureFixture) -> None:
    assert main([]) == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: plume-pilot")
    for face in ("fly", "sitl", "demo", "experiment", "bench"):
        assert face in out


def test_python_dash_m_runs_the_command() -> None:
    for mod in ("plume_pilot", "plume_pilot.cli"):
        p = subprocess.run(
            [sys.executable, "-m", mod, "sitl", "--help"], capture_output=True, text=True, timeout=60
        )
        assert p.returncode == 0 and p.stdout.startswith("usage: plume-pilot sitl"), p.stderr


def test_the_sitl_face_is_the_sitls_own_command_line(monkeypatch: pytest.MonkeyPatch) -> None:
    from sim.sitl.cli import build_parser as sitl_parser

    monkeypatch.setenv("COLUMNS", "100")  # one help width in here and in the children
    for cmd, prog in (["sim.sitl"], "python -m sim.sitl"), (["plume_pilot", "sitl"], "plume-pilot sitl"):
        p = subprocess.run([sys.executable, "-m", *cmd, "--help"], capture_output=True, text=True, timeout=60)
        assert p.returncode == 0, p.stderr
        assert p.stdout == sitl_parser(prog).format_help()


@pytest.mark.parametrize("face", ["fly", "sitl", "demo", "experiment", "bench"])
def test_every_option_has_help_and_shows_its_default(face: str) -> None:
    parser = _faces()[face]
    text = " ".join(parser.format_help().split())
    for action in parser._actions:
        if action.help == argparse.SUPPRESS or isinstance(action, argparse._HelpAction):
            continue
        name = "/".join(action.option_strings) or action.dest
        assert action.help, f"{face} {name}: no help text"
        if any(action.default is v for v in (None, False)):
            continue
        help_text = " ".join(action.help.split())
        assert f"(default: {action.default})" in text or "default" in help_text, f"{face} {name}"


def test_sitl_autopilot_and_seed_defaults_in_help() -> None:
    text = " ".join(_faces()["sitl"].format_help().split())
    assert "failsafes) (default: px4)" in text
    assert "noise (>= 0) (default: 0)" in text


@pytest.mark.parametrize(
    "argv",
    [
        ["fly", "--timeout", "-1"],
        ["sitl", "--speed", "-1"],
        ["demo", "--seed", "-1"],
        ["experiment", "paper/ti_sweep.yaml", "--out", "unused", "--workers", "0"],
        ["experiment", "no/such/experiment.yaml", "--out", "unused"],
        ["bench", "--fields", "0"],
        ["campaign", "campaign/demo.yaml", "--out", "unused", "--workers", "0"],
    ],
    ids=lambda a: " ".join(a[:2]),
)
def test_every_face_says_its_name_before_an_error(
    argv: list[str], capsys: pytest.CaptureFixture, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)  # nothing is written, but if it were, not into the checkout
    try:
        rc = main(argv)
    except SystemExit as e:  # argparse's own checks
        rc = e.code
    assert rc == 2
    err = capsys.readouterr().err
    assert err.splitlines()[-1].startswith(f"plume-pilot {argv[0]}: error: "), err
    assert not any(tmp_path.iterdir())
