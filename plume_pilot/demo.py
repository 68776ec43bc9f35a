"""``plume-pilot demo``: fly the moth strategy against the bundled SITL autopilot, one command.

Starts the SITL (``plume-pilot sitl``) as a subprocess on a free loopback port, running
faster than real time, flies ``missions/demo.yaml`` with the same code as ``plume-pilot
fly``, then judges the flight by the simulator's ground truth (not the pilot's own word)
and draws the flight path over the plume.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
MISSIONS = ROOT / "missions"
DEMO_MISSION = MISSIONS / "demo.yaml"
DEMO_SCENARIO = MISSIONS / "sitl" / "demo.yaml"
BENCH_MISSION = MISSIONS / "bench.yaml"


class SitlProcess:
    """The bundled SITL as a subprocess sending to ``udpout:127.0.0.1:port``. Stopped with
    SIGINT on exit (it then writes its final truth record), killed if it does not stop."""

    def __init__(self, scenario: str | Path, port: int, *, speed: float = 10.0, autopilot: str = "px4",
                 seed: int = 0, truth: str | Path | None = None, duration_s: float | None = None,
                 log: str | Path | None = None) -> None:
        self.cmd = [sys.executable, "-m", "plume_pilot.cli", "sitl", "--scenario", str(scenario),
                    "--autopilot", autopilot, "--mavlink", f"udpout:127.0.0.1:{port}",
                    "--speed", str(speed), "--seed", str(seed)]
        if truth is not None:
            self.cmd += ["--truth", str(truth)]
        if duration_s is not None:
            self.cmd += ["--duration", str(duration_s)]
        self.log = Path(log) if log else None
        self.proc: subprocess.Popen | None = None
        self.returncode: int | None = None

    def __enter__(self) -> SitlProcess:
        out = open(self.log, "w") if self.log else subprocess.DEVNULL
        self.proc = subprocess.Popen(self.cmd, stdout=out, stderr=subprocess.STDOUT if self.log else out,
                                     cwd=ROOT, start_new_session=True)
        if self.log:
            out.close()
        return self

    def stop(self, timeout_s: float = 10.0) -> int | None:
        p = self.proc
        if p is None or self.returncode is not None:
            return self.returncode
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
            try:
                p.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        self.returncode = p.returncode
        return self.returncode

    def __exit__(self, *exc: object) -> None:
        self.stop()


def read_truth(path: Path) -> tuple[list[dict], list[dict], dict | None]:
    """(state records, event records, final record) of a SITL truth file."""
    states, events, final = [], [], None
    if not path.exists():
        return states, events, final
    for line in path.read_text().splitlines():
        if not line.strip():
            continue
        try:
            r = json.loads(line)
        except json.JSONDecodeError:
            continue
        if r.get("type") == "state":
            states.append(r)
        elif r.get("type") == "event":
            events.append(r)
        elif r.get("type") == "final":
            final = r
    return states, events, final


def plot_flight(png: Path, scenario_path: Path, states: list[dict], seed: int = 0) -> None:
    """The flight path (truth, plume frame) over the plume's time-averaged concentration."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from plume_pilot import dataconf
    from sim.plume import PuffField
    from sim.sitl.scenario import Scenario
    from sim.wind import WindField

    scen = dataconf.load(Scenario, scenario_path)
    xy = np.array([s["plume_xy_m"] for s in states]) if states else np.zeros((0, 2))
    x_hi = max(10.0, float(xy[:, 0].max()) + 3 if len(xy) else 10.0)
    x_lo = min(-2.0, float(xy[:, 0].min()) - 1 if len(xy) else -2.0)
    y_hi = max(4.0, float(np.abs(xy[:, 1]).max()) + 2 if len(xy) else 4.0)
    gx, gy = np.meshgrid(np.linspace(x_lo, x_hi, 140), np.linspace(-y_hi, y_hi, 80))
    world = scen.world
    rng = np.random.default_rng(seed)
    wind = WindField.single(world.wind, rng, 120.0)
    field = PuffField(world.plume, wind)
    acc = np.zeros(gx.size)
    pts = np.stack([gx.ravel(), gy.ravel()], axis=1)[None]
    z = world.plume.source_height_m
    dt, n = 0.1, 0
    for k in range(int(90 / dt)):
        field.step(dt)
        if k * dt > 30 and k % 10 == 0:  # after the plume is established, once a second
            acc += field.concentration(pts, z)[0]
            n += 1
    mean_c = (acc / max(n, 1)).reshape(gx.shape)
    fig, ax = plt.subplots(figsize=(9, 4.5))
    thr = world.plume.threshold
    im = ax.pcolormesh(gx, gy, np.log10(np.maximum(mean_c, thr * 1e-3)), shading="auto", cmap="Greens",
                       vmin=np.log10(thr * 1e-2))
    fig.colorbar(im, ax=ax, label="log10 mean concentration (model, illustrative)")
    if len(xy):
        ax.plot(xy[:, 0], xy[:, 1], "-", color="tab:red", lw=1.2, label="flight path (SITL truth)")
        ax.plot(xy[0, 0], xy[0, 1], "o", color="tab:blue", label="start")
        ax.plot(xy[-1, 0], xy[-1, 1], "s", color="tab:orange", label="end")
    ax.plot(0, 0, "*", color="k", ms=14, label="source")
    ax.set_xlabel("x, downwind from the source (m)")
    ax.set_ylabel("y, crosswind (m)")
    ax.set_aspect("equal")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title("plume-pilot demo: moth-inspired search (wind blows to +x)")
    fig.tight_layout()
    fig.savefig(png, dpi=120)
    plt.close(fig)


def run_demo(mission_path: Path = DEMO_MISSION, scenario_path: Path = DEMO_SCENARIO, *,
             out_dir: Path | None = None, speed: float = 10.0, autopilot: str = "px4", seed: int = 0,
             plot: bool = True, quiet: bool = False) -> dict:
    """Fly the demo; returns a dict with the pilot's outcome, the truth's verdict and paths."""
    from plume_pilot.fly import fly_mission
    from plume_pilot.mission import load_mission
    from plume_pilot.vehicle.mavlink import MavlinkVehicle

    # Absolute: the SITL subprocess runs from the package root, not the caller's directory.
    out = (out_dir or Path("plume-pilot-demo") / time.strftime("%Y%m%d-%H%M%S")).resolve()
    out.mkdir(parents=True, exist_ok=True)
    mission = load_mission(mission_path)
    truth = out / "truth.jsonl"
    vehicle = MavlinkVehicle("udpin:127.0.0.1:0", tlog=out / "flight.tlog")
    port = vehicle.open()
    sitl = SitlProcess(scenario_path, port, speed=speed, autopilot=autopilot, seed=seed, truth=truth,
                       log=out / "sitl.log")
    with sitl:
        res = fly_mission(mission, vehicle, out, quiet=quiet)
    states, events, final = read_truth(truth)
    png = out / "flight.png"
    if plot:
        plot_flight(png, scenario_path, states, seed)
    verdict = judge(res.summary, states, final)
    est = res.summary["source_estimate"]["ned_m"]
    if est is not None:
        from plume_pilot import dataconf
        from sim.sitl.scenario import Scenario
        src = dataconf.load(Scenario, scenario_path).source_ned_m
        verdict["source_estimate_error_m"] = math.hypot(est[0] - src[0], est[1] - src[1])
    (out / "verdict.json").write_text(json.dumps(verdict, indent=2))
    return {"pilot": res.summary, "truth_final": final, "truth_events": events, "out_dir": str(out),
            "png": str(png) if plot else None, "success": verdict["success"], "verdict": verdict,
            "sitl_returncode": sitl.returncode}


def judge(summary: dict, states: list[dict], final: dict | None) -> dict:
    """The ground truth's verdict on the search (up to the pilot's end of mission, so a
    return-to-launch afterwards cannot count): closest approach to the source, and the
    paper's criterion, crossing the source line (x = 0) within a radius.

    ``success`` is the truth's alone: the vehicle came within the scenario's largest radius
    of the source during the search. Whether the pilot *knew* it (declared arrival) is a
    separate question, reported as ``arrival_declared`` and ``pilot_claim_correct``; a
    pilot that declares arrival far from the source is wrong, and one that reaches the
    source but calls the plume lost has missed it."""
    t_end = summary["times_s"]["end"] or 0.0
    during = [s for s in states if s["t_s"] <= t_end + 1e-6]
    closest = min((math.hypot(*s["plume_xy_m"]) for s in during), default=float("nan"))
    radii = sorted(float(r) for r in (final or {}).get("success", {}) or {"2.0": 0})
    t_x = (final or {}).get("crossing_t_s")
    crossed = t_x is not None and t_x <= t_end + 1e-6
    y_x = (final or {}).get("crossing_plume_y_m") if crossed else None
    radius = radii[-1] if radii else 2.0
    reached = bool(closest <= radius)
    return {
        "search_end_s": t_end, "closest_approach_m": closest, "success_radius_m": radius,
        "crossed_source_line": crossed, "crossing_y_m": y_x,
        "crossing_success": {str(r): bool(crossed and abs(y_x) <= r) for r in radii},
        "arrival_declared": summary["outcome"] == "arrived",
        "success": reached,
        "pilot_claim_correct": (summary["outcome"] == "arrived") == reached,
        "autopilot_failsafes": (final or {}).get("failsafes", []),
    }


def _handler(args: argparse.Namespace) -> int:
    from plume_pilot.dataconf import ConfigError
    from plume_pilot.vehicle import VehicleError

    out_dir = Path(args.out) if args.out else None
    if out_dir is not None:
        try:  # before starting anything: an unusable --out is bad input
            out_dir.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            print(f"plume-pilot demo: error: --out {out_dir}: cannot create the directory "
                  f"({e.strerror or e})", file=sys.stderr)
            return 2
    try:
        r = run_demo(Path(args.mission), Path(args.scenario), out_dir=out_dir,
                     speed=args.speed, autopilot=args.autopilot, seed=args.seed, quiet=args.quiet)
    except ConfigError as e:
        print(f"plume-pilot demo: error: {e}", file=sys.stderr)
        return 2
    except VehicleError as e:
        print(f"plume-pilot demo: {e} (SITL log in the output directory)", file=sys.stderr)
        return 3
    p, f, v = r["pilot"], r["truth_final"], r["verdict"]
    print(f"pilot: {p['outcome']} ({p['reason']}); {p['autopilot']}, end action {p['end_action']}")
    if f is None:
        print("truth: no final record from the SITL")
        return 3
    cross = (f"crossed the source line at y = {v['crossing_y_m']:+.2f} m" if v["crossed_source_line"]
             else "did not cross the source line")
    print(f"truth: closest approach to the source during the search {v['closest_approach_m']:.2f} m "
          f"(success radius {v['success_radius_m']:g} m); {cross}; "
          f"autopilot failsafes: {', '.join(v['autopilot_failsafes']) or 'none'}")
    if "source_estimate_error_m" in v:
        e = p["source_estimate"]["ned_m"]
        print(f"pilot's source estimate (strongest odour) N {e[0]:.1f} E {e[1]:.1f}: "
              f"{v['source_estimate_error_m']:.2f} m from the true source")
    claim = ("declared arrival" if v["arrival_declared"] else f"did not declare arrival ({p['outcome']})")
    agree = "agrees with the truth" if v["pilot_claim_correct"] else "DISAGREES with the truth"
    print(f"pilot {claim}: {agree}")
    print(f"result (ground truth): {'SUCCESS, reached the source' if v['success'] else 'NOT REACHED'}")
    print(f"logs: {r['out_dir']} (flight.tlog, trajectory.csv, summary.json, truth.jsonl, verdict.json"
          f"{', flight.png' if r['png'] else ''})")
    return 0 if v["success"] else 1


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "demo", help="fly the moth strategy against the bundled SITL (no arguments needed)",
        description="Start the bundled SITL autopilot, fly missions/demo.yaml, print the outcome "
                    "judged by the simulator's ground truth, write logs and a PNG.")
    p.add_argument("--mission", default=str(DEMO_MISSION), help=argparse.SUPPRESS)
    p.add_argument("--scenario", default=str(DEMO_SCENARIO), help=argparse.SUPPRESS)
    p.add_argument("--out", help="output directory (default ./plume-pilot-demo/<timestamp>)")
    # 10x: a demo flight (~100-250 s of sim time) takes 10-25 s. Faster factors work too, but
    # the SITL catches up scheduling hiccups in bursts, and at 20x a 50 ms stall of the machine
    # is a whole second of vehicle time without setpoints (PX4's offboard-loss limit).
    p.add_argument("--speed", type=float, default=10.0, help="SITL speed-up factor (default 10)")
    p.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_handler)

