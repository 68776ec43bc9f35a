"""Fly the moth strategy against the bundled SITL autopilot: the library under ``plume-pilot demo``.

Starts the SITL as a subprocess on a free loopback port, in lockstep with the pilot (as
fast as both processes allow, and the same flight every run for a seed; ``speed`` runs it
at a fixed speed-up instead, the way a real-time SITL behaves), flies ``missions/demo.yaml``
with the same code as ``plume-pilot fly``, then judges the flight by the simulator's ground
truth (not the pilot's own word) and draws the flight path over the plume.
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path

from plume_common import dataconf, resources
from plume_pilot.bundled_sitl import belief_reach_error, load_scenario
from plume_pilot.flight import FlightResult, fly_mission
from plume_pilot.metrics import judge, source_estimate_error_m
from plume_pilot.mission import Mission, load_mission
from plume_pilot.threshold import mission_in_world
from plume_pilot.vehicle import VehicleError
from plume_pilot.vehicle.mavlink import MavlinkVehicle
from sim.sitl.process import SitlProcess, read_truth
from sim.sitl.scenario import Scenario

DEMO_MISSION = resources.demo_mission()
DEMO_SCENARIO = resources.demo_scenario()
BENCH_MISSION = resources.bench_mission()


# Lines of the SITL's log quoted when it exits by itself.
LOG_TAIL_LINES = 10
# The SITL's ground truth, in the demo's directory.
TRUTH_NAME = "truth.jsonl"


class SitlExited(VehicleError):
    """The SITL the demo started exited before the pilot heard from it; the message has its
    exit code and the last lines of its log."""


class _SitlWatch:
    """Waits on the SITL process in a thread; if it exits before :meth:`stop` (by itself: a
    bad argument, a crash), says so at once through ``on_exit(text)`` and makes the pilot's
    connect give up instead of waiting out its heartbeat timeout."""

    def __init__(
        self, sitl: SitlProcess, vehicle: MavlinkVehicle, on_exit: Callable[[str], object] | None
    ) -> None:
        self.sitl, self.vehicle, self.on_exit = sitl, vehicle, on_exit
        self.message: str | None = None
        self._stopping = threading.Event()
        self._thread = threading.Thread(target=self._wait, name="demo-sitl-watch", daemon=True)
        self._thread.start()

    def _wait(self) -> None:
        rc = self.sitl.proc.wait() if self.sitl.proc is not None else None
        if self._stopping.is_set():
            return
        tail = log_tail(self.sitl.log) if self.sitl.log else []
        quoted = "\n".join(f"    {ln}" for ln in tail)
        where = f"; the last lines of {self.sitl.log}:\n{quoted}" if tail else ""
        self.message = f"the SITL exited by itself (exit code {rc}){where}"
        self.vehicle.abort_connect(self.message)
        if self.on_exit is not None:
            self.on_exit(self.message)

    def stop(self) -> None:
        """From here on the SITL's exit is ours (the with-block stopping it)."""
        self._stopping.set()


def log_tail(path: Path, n: int = LOG_TAIL_LINES) -> list[str]:
    """The last ``n`` non-empty lines of a text file (none if it cannot be read)."""
    try:
        with open(path, errors="replace") as f:
            return list(deque((ln.rstrip() for ln in f if ln.strip()), maxlen=n))
    except OSError:
        return []


def plot_flight(png: Path, scenario_path: Path, states: list[dict]) -> None:
    """The flight path (truth, plume frame) over the plume's long-time mean concentration
    (:func:`plume_pilot.report.plume_mean.mean_concentration`: analytic, no sampling)."""
    import numpy as np
    from matplotlib.figure import Figure

    from plume_pilot.report.plume_mean import backdrop

    scen = dataconf.load(Scenario, scenario_path)
    xy = np.array([s["plume_xy_m"] for s in states]) if states else np.zeros((0, 2))
    x_hi = max(10.0, float(xy[:, 0].max()) + 3 if len(xy) else 10.0)
    x_lo = min(-2.0, float(xy[:, 0].min()) - 1 if len(xy) else -2.0)
    y_hi = max(4.0, float(np.abs(xy[:, 1]).max()) + 2 if len(xy) else 4.0)
    # A bare Figure draws with the Agg canvas: no pyplot, no global backend.
    fig = Figure(figsize=(9, 4.5))
    ax = fig.subplots()
    backdrop(fig, ax, scen.world, (x_lo, x_hi), y_hi, nx=280, ny=160)
    if len(xy):
        ax.plot(xy[:, 0], xy[:, 1], "-", color="tab:red", lw=1.2, label="flight path (SITL truth)")
        ax.plot(xy[0, 0], xy[0, 1], "o", color="tab:blue", label="start")
    ax.plot(0, 0, "*", color="k", ms=14, label="source", zorder=4)
    if len(xy):  # above the source star: a search that ends at the source must show it
        ax.plot(xy[-1, 0], xy[-1, 1], "s", color="tab:orange", mec="k", label="end of flight", zorder=5)
    ax.set_xlabel("x, downwind from the source (m)")
    ax.set_ylabel("y, crosswind (m)")
    ax.set_aspect("equal")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title("plume-pilot demo: moth-inspired search (wind blows to +x)")
    fig.tight_layout()
    fig.savefig(png, dpi=120)


def _demo_mission(mission_path: Path, scenario_path: Path) -> Mission:
    """The mission, its threshold filled in from the scenario's world; ConfigError for a
    mission whose belief cannot reach where the scenario puts the vehicle or the source."""
    scenario = load_scenario(scenario_path)
    mission = mission_in_world(load_mission(mission_path), scenario.world)
    unreachable = belief_reach_error(mission, scenario)
    if unreachable is not None:
        raise dataconf.ConfigError(unreachable[1], unreachable[0], f"{mission_path} (in {scenario_path})")
    return mission


def _verdict(summary: dict, states: list[dict], final: dict | None, scenario_path: Path) -> dict:
    """The truth's verdict on the flight, with the source estimate's error when the pilot
    made one."""
    verdict = judge(summary, states, final)
    est = summary["source_estimate"]["ned_m"]
    if est is not None:
        scen = dataconf.load(Scenario, scenario_path)
        verdict["source_estimate_error_m"] = source_estimate_error_m((est[0], est[1]), scen)
    return verdict


def run_demo(
    mission_path: Path = DEMO_MISSION,
    scenario_path: Path = DEMO_SCENARIO,
    *,
    out_dir: Path | None = None,
    speed: float | None = None,
    autopilot: str = "px4",
    seed: int = 0,
    plot: bool = True,
    quiet: bool = False,
    on_sitl_exit: Callable[[str], object] | None = None,
) -> dict:
    """Fly the demo; returns a dict with the pilot's outcome, the truth's verdict and paths.
    ``speed`` None (default): lockstep; a number > 0: the SITL at that speed-up factor.
    ``seed`` >= 0. A SITL that exits by itself is reported at once to ``on_sitl_exit(text)``
    (from another thread); before the pilot heard from it, that is :class:`SitlExited`."""
    if speed is not None and not (math.isfinite(speed) and speed > 0):
        raise ValueError(f"speed: must be a finite number > 0 (or None for lockstep), got {speed}")
    if seed < 0:
        raise ValueError(f"seed: must be >= 0, got {seed}")
    # Absolute: the SITL subprocess runs from the package root, not the caller's directory.
    out = (out_dir or Path("plume-pilot-demo") / time.strftime("%Y%m%d-%H%M%S")).resolve()
    out.mkdir(parents=True, exist_ok=True)
    mission = _demo_mission(mission_path, scenario_path)
    truth = out / TRUTH_NAME
    res, sitl_rc = _fly(mission, scenario_path, out, speed, autopilot, seed, quiet, on_sitl_exit)
    states, events, final = read_truth(truth)
    png = out / "flight.png"
    if plot:
        plot_flight(png, scenario_path, states)
    verdict = _verdict(res.summary, states, final, scenario_path)
    (out / "verdict.json").write_text(json.dumps(verdict, indent=2))
    return {
        "pilot": res.summary,
        "truth_final": final,
        "truth_events": events,
        "out_dir": str(out),
        "png": str(png) if plot else None,
        "success": verdict["success"],
        "verdict": verdict,
        "sitl_returncode": sitl_rc,
    }


def _fly(
    mission: Mission,
    scenario_path: Path,
    out: Path,
    speed: float | None,
    autopilot: str,
    seed: int,
    quiet: bool,
    on_sitl_exit: Callable[[str], object] | None,
) -> tuple[FlightResult, int | None]:
    """Fly ``mission`` against a SITL subprocess (lockstep when ``speed`` is None), its logs
    and truth in ``out``; the pilot's result and the SITL's exit code."""
    lockstep = speed is None
    vehicle = MavlinkVehicle("udpin:127.0.0.1:0", tlog=out / "flight.tlog", lockstep=lockstep)
    port = vehicle.open()
    sitl = SitlProcess(
        scenario_path,
        port,
        lockstep=lockstep,
        speed=1.0 if speed is None else speed,
        autopilot=autopilot,
        seed=seed,
        truth=out / TRUTH_NAME,
        log=out / "sitl.log",
    )
    with sitl:
        watch = _SitlWatch(sitl, vehicle, on_sitl_exit)
        try:
            res = fly_mission(mission, vehicle, out, quiet=quiet)
        except VehicleError as e:
            if watch.message is not None:
                raise SitlExited(watch.message) from e
            raise
        finally:
            watch.stop()
    return res, sitl.returncode
