"""A non-editable install works from any directory: the wheel carries every package and the
bundled ``missions/`` (as ``plume_pilot.missions``), and the installed command finds them.

The wheel is built from a copy of the sources (the build leaves nothing in the checkout) and
installed without dependencies into a fresh venv in tmp_path that reuses this venv's
installed dependencies, so no network is needed."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
TOPS = ("plume_pilot", "sim", "plume_common")


def source_packages() -> set[str]:
    """Every directory with Python files under the top-level packages, as a dotted name."""
    out = set()
    for top in TOPS:
        for f in (REPO / top).rglob("*.py"):
            if "__pycache__" not in f.parts:
                out.add(".".join(f.parent.relative_to(REPO).parts))
    return out


def test_every_package_is_listed_in_pyproject() -> None:
    # The packages are listed, not discovered (discovery cannot map missions/ into
    # plume_pilot.missions): a new package left out of the list would be missing from a wheel.
    listed = set(tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    assert source_packages() <= listed, f"add to [tool.setuptools] packages: {source_packages() - listed}"
    assert listed - source_packages() == {"plume_pilot.missions"}


def test_mavsdk_is_optional_and_only_its_backend_imports_it() -> None:
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    assert not any(d.startswith("mavsdk") for d in project["dependencies"])
    for extra in ("test", "mavsdk"):
        assert any(d.startswith("mavsdk") for d in project["optional-dependencies"][extra])
    backend = REPO / "plume_pilot" / "vehicle" / "mavsdk"
    for top in TOPS:
        for f in (REPO / top).rglob("*.py"):
            if backend not in f.parents:
                assert not re.search(r"^\s*(import|from) mavsdk\b", f.read_text(), re.M), f
    # Importing the backend (or the CLI) never imports mavsdk: only making a vehicle does.
    code = "import sys, plume_pilot.vehicle.mavsdk, plume_pilot.cli; assert 'mavsdk' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True, cwd=REPO)


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The bin/ directory of a fresh venv with the project's wheel installed."""
    tmp = tmp_path_factory.mktemp("packaging")
    src = tmp / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy(REPO / name, src / name)
    for name in (*TOPS, "missions"):
        shutil.copytree(REPO / name, src / name, ignore=shutil.ignore_patterns("__pycache__"))
    wheels = tmp / "wheels"
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(wheels), str(src)],
        check=True,
        capture_output=True,
        timeout=300,
    )
    (wheel,) = wheels.glob("plume_pilot-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for rel in ("missions/paper/ti_sweep.yaml", "missions/sitl/demo.yaml", "missions/demo.yaml"):
        assert f"plume_pilot/{rel}" in names
    for pkg in source_packages():
        assert f"{pkg.replace('.', '/')}/__init__.py" in names, pkg
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120)
    purelib = Path(
        subprocess.run(
            [str(venv / "bin" / "python"), "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
            check=True,
            capture_output=True,
            text=True,
        ).stdout.strip()
    )
    # This venv's dependencies (numpy, pymavlink, ...): every site directory this interpreter
    # reads, after the fresh venv's own site-packages. A path line does not run that
    # directory's .pth files, so the checkout's editable install stays out.
    site_dirs = [p for p in sys.path if Path(p).name in ("site-packages", "dist-packages")]
    (purelib / "deps.pth").write_text("\n".join(site_dirs) + "\n")
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "--python",
            str(venv / "bin" / "python"),
            "install",
            "--no-deps",
            "-q",
            str(wheel),
        ],
        check=True,
        capture_output=True,
        timeout=300,
    )
    return venv / "bin"


def _run(bin_dir: Path, cwd: Path, *args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    return subprocess.run(
        [str(bin_dir / "plume-pilot"), *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def test_installed_package_is_the_wheel(installed: Path, tmp_path: Path) -> None:
    p = subprocess.run(
        [
            str(installed / "python"),
            "-c",
            "import plume_pilot, sim; from plume_common import resources; "
            "print(plume_pilot.__file__); print(sim.__file__); "
            "print(resources.resolve('missions/paper/ti_sweep.yaml')); "
            "print(resources.resolve('paper/ti_sweep.yaml')); print(resources.demo_scenario())",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        check=True,
    )
    lines = [Path(x) for x in p.stdout.split()]
    venv = installed.parent
    for path in lines:
        assert venv in path.parents, path  # the wheel's copy, not the checkout's
    assert lines[2] == lines[3] and lines[2].is_file() and lines[4].is_file()


def test_installed_commands_run_from_anywhere(installed: Path, tmp_path: Path) -> None:
    p = _run(installed, tmp_path, "demo", "--help")
    assert p.returncode == 0 and "bundled SITL" in p.stdout, p.stderr
    p = _run(installed, tmp_path, "experiment", "--help")
    assert p.returncode == 0 and "paper/ti_sweep.yaml" in p.stdout, p.stderr
    # The packaged paper file is found and loads under both names (a full run is the
    # bench's job): the two are the same experiment, which the command refuses to run twice.
    p = _run(
        installed, tmp_path, "experiment", "missions/paper/ti_sweep.yaml", "paper/ti_sweep.yaml", "--out", "o"
    )
    assert p.returncode == 2 and "names must differ, got ['ti_sweep', 'ti_sweep']" in p.stderr, p.stderr
    p = _run(installed, tmp_path, "experiment", "missions/paper/nope.yaml", "--out", "o")
    assert p.returncode == 2 and "missions/paper/nope.yaml" in p.stderr, p.stderr
    # A tiny experiment of the user's, run by the installed command into --out.
    (tmp_path / "tiny.yaml").write_text(
        "name: tiny\nsweep:\n  wind.turbulence_intensity: [0.3]\n"
        "n_fields: 1\nfliers_per_field: 2\ntime_limit_s: 3.0\n"
    )
    p = _run(installed, tmp_path, "experiment", "tiny.yaml", "--out", "run", "--workers", "1")
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "run" / "flights.csv").is_file() and (tmp_path / "run" / "summary.json").is_file()
    # The bundled SITL scenario by its repository path, and the default scenario.
    for scen in (["--scenario", "missions/sitl/demo.yaml"], []):
        p = _run(
            installed,
            tmp_path,
            "sitl",
            *scen,
            "--speed",
            "50",
            "--duration",
            "1",
            "--mavlink",
            "udpin:127.0.0.1:0",
        )
        assert p.returncode == 0, p.stderr
        assert json.loads(p.stdout.splitlines()[-1])["t_s"] == pytest.approx(1.0)
