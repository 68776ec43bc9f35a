"""`plume-pilot bench` smoke test at a tiny size: it runs, agrees with the brute force, and
prints every section. Nothing about wall time is asserted."""

from __future__ import annotations

from pathlib import Path

import pytest

from plume_pilot import bench, cli

TINY = """\
name: tiny
sweep:
  wind.turbulence_intensity: [0.3]
n_fields: 2
fliers_per_field: 3
time_limit_s: 5.0
"""


def test_bench_runner_agrees_with_brute_force() -> None:
    res = bench.bench_runner(n_fields=2, n_fliers=3, steps=3, brute_steps=2, warm_s=8.0)
    assert res["same positions after brute-force steps"] is True
    assert res["vectorised flier-steps/s (median of steps)"] > 0
    assert res["brute-force flier-steps/s (median of steps)"] > 0


def test_bench_cli_smoke(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    (tmp_path / "tiny.yaml").write_text(TINY)
    rc = cli.main(
        [
            "bench",
            "--fields",
            "2",
            "--fliers",
            "3",
            "--steps",
            "2",
            "--brute-steps",
            "1",
            "--paper-dir",
            str(tmp_path),
            "--workers",
            "1",
            "--out",
            str(tmp_path / "o"),
            "--no-hooks",
        ]
    )
    assert rc == 0
    out = capsys.readouterr().out
    for label in (
        "vectorised flier-steps/s (median of steps)",
        "brute-force flier-steps/s (median of steps)",
        "speed-up",
        "sweep wall time (s)",
        "peak RSS",
        "same positions after brute-force steps     True",
    ):
        assert label in out
    assert "flights                                    6\n" in out
    assert (tmp_path / "o" / "tiny" / "summary.json").exists()


def test_bench_empty_paper_dir_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    rc = cli.main(
        [
            "bench",
            "--fields",
            "1",
            "--fliers",
            "1",
            "--steps",
            "1",
            "--brute-steps",
            "1",
            "--paper-dir",
            str(tmp_path),
            "--no-hooks",
        ]
    )
    assert rc == 2
    assert "no experiment files" in capsys.readouterr().err
