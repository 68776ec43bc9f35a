"""``plume-pilot bench``: speed and memory, measured side by side in one run (library:
``plume_pilot.bench``)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from plume_common import resources
from plume_pilot.cli.common import BUNDLED, HelpFormatter, cli_error


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "bench",
        help="measure runner speed vs brute force, memory and the full paper sweep",
        description="Vectorised vs brute-force flier-steps/s on the same seeded field, their ratio, "
        "peak memory, and the wall time of every missions/paper/*.yaml; then the "
        "sections of other subsystems (SITL, fly).",
        formatter_class=HelpFormatter,
    )
    p.add_argument("--fields", type=int, default=10, help="fields in the measured batch")
    p.add_argument("--fliers", type=int, default=100, help="fliers per field")
    p.add_argument("--steps", type=int, default=200, help="vectorised steps timed")
    p.add_argument("--brute-steps", type=int, default=3, help="brute-force steps timed")
    p.add_argument(
        "--paper-dir",
        type=Path,
        default=None,
        help="directory of experiment files for the sweep (default: the bundled missions/paper; "
        + BUNDLED.format(example="missions/paper")
        + ")",
    )
    p.add_argument("--workers", type=int, default=None, help="sweep worker processes (default: all cores)")
    _register_sweep(p)
    _register_dask(p)
    p.add_argument("--out", type=Path, default=None, help="keep the sweep's outputs here (default: discard)")
    p.add_argument("--no-hooks", action="store_true", help="skip the other subsystems' sections (SITL, fly)")
    _register_soak(p)
    p.set_defaults(func=run)


def _register_sweep(p: argparse.ArgumentParser) -> None:
    p.add_argument("--no-sweep", action="store_true", help="skip the full-sweep wall time")
    p.add_argument(
        "--sweep-repeats",
        type=int,
        default=3,
        metavar="N",
        help="runs of the compiled sweep; medians are reported beside each run (default: 3; "
        "the numpy reference, ~6 min, runs once)",
    )
    p.add_argument(
        "--no-numpy-sweep",
        action="store_true",
        help="time the sweep with the compiled kernel only (default: also its numpy reference)",
    )
    p.add_argument(
        "--curves",
        type=Path,
        default=None,
        metavar="DIR",
        help="measure the cost curves (flier-steps/s and peak memory vs fliers 10-1e5 and vs live "
        "puffs, both kernels) and write DIR/cost_curves.csv and .png",
    )
    p.add_argument(
        "--curve-fliers",
        type=int,
        nargs="+",
        default=None,
        metavar="N",
        help="fliers of the fliers curve (default: 10 100 1000 10000 100000)",
    )
    p.add_argument(
        "--curve-repeats",
        type=int,
        default=3,
        metavar="N",
        help="runs of every cost-curve point (each in a fresh process, in rounds over the grid); "
        "the median is reported with the lowest and highest (default: 3)",
    )


def _register_dask(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--dask",
        action="store_true",
        help="measure a ~20,000-flight file on a local Dask cluster of 1 and 2 workers",
    )
    p.add_argument("--dask-flights", type=int, default=20_000, help="flights of the Dask file")
    p.add_argument(
        "--dask-repeats",
        type=int,
        default=3,
        metavar="N",
        help="pairs of 1- and 2-worker runs, in turn; medians are reported (default: 3)",
    )
    p.add_argument(
        "--campaign-dask",
        action="store_true",
        help="measure a campaign of full-loop SITL flights (missions/campaign/demo.yaml) on a local "
        "Dask cluster of 1 and 2 workers, as campaign --scheduler flies it (pairs: --dask-repeats)",
    )
    p.add_argument("--campaign-dask-flights", type=int, default=20, help="flights of the Dask campaign")


def _register_soak(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group(
        "robustness soak (--soak)",
        "Lockstep SITL flights (a seeded flight is the same flight whatever the load; a stretch "
        "where the SITL ran on without the pilot is reported): junk datagrams into the SITL and "
        "the pilot during a flight against the same flight without junk; consecutive flights "
        "without a failsafe; unsigned commands against a signed SITL. Writes --out/soak.json "
        "(after each phase) and --out/flights.csv (per flight); exits 1 if a figure fails.",
    )
    v = p.add_argument_group(
        "vehicle step responses (--vehicle-step)",
        "The SITL multicopter model's velocity step 0 -> 1 m/s per flavour, in still air and in "
        "1 m/s crosswind at TI 0.15: writes the figure and prints the rise/overshoot table "
        "(sim/sitl/README.md, Vehicle dynamics).",
    )
    v.add_argument("--vehicle-step", metavar="PNG", help="write the step-response figure here instead")
    i = p.add_argument_group(
        "the pilot's step with infotaxis (--infotaxis-step)",
        "Times the navigator step (N = 1) and the whole search step over full flights of "
        "missions/infotaxis.yaml in the demo world on the in-process ideal vehicle; median, p99, "
        "max against the 10 Hz step budget, and the margin on a machine assumed 4x slower.",
    )
    i.add_argument("--infotaxis-step", action="store_true", help="run only this measurement")
    i.add_argument("--infotaxis-flights", type=int, default=3, help="flights timed (world seeds 0..)")
    f = p.add_argument_group(
        "full-loop field flights (--field-flights N)",
        "Flies the first N flights of missions/campaign/field.yaml as the campaign flies them "
        "(lockstep SITL subprocess, the real pilot over loopback UDP), one after another: wall "
        "time, real-time ratio, and the CPU of the pilot and of the SITL per flight (medians).",
    )
    f.add_argument("--field-flights", type=int, metavar="N", help="run only this measurement, N flights")
    f.add_argument("--field-seed", type=int, default=9500, help="world seed of the first flight")
    s = p.add_argument_group(
        "infotaxis in the experiments (--infotaxis-speed)",
        "The navigator alone (compiled twin, numpy reference, cast-and-surge; flier-steps/s, "
        "medians and ratios), a runner batch of --fields x --fliers for 300 s flown by infotaxis and "
        "by crossing_time on the same fields (wall and CPU), and memory per flier.",
    )
    s.add_argument("--infotaxis-speed", action="store_true", help="run only this measurement")
    s.add_argument("--infotaxis-repeats", type=int, default=3, help="runs of the navigator alone")
    g.add_argument("--soak", action="store_true", help="run the robustness soak instead of the bench")
    g.add_argument("--frames", type=int, default=100_000, help="junk datagrams over the junk flights")
    g.add_argument("--flights", type=int, default=50, help="consecutive lockstep flights")
    g.add_argument(
        "--unsigned-commands", type=int, default=5_000, help="unsigned commands sent to the signed SITL"
    )
    g.add_argument("--soak-seed", type=int, default=2026, help="seed of the flights and the junk")
    g.add_argument(
        "--soak-max-time",
        type=float,
        default=None,
        metavar="S",
        help="shorten the mission to S vehicle seconds (default: the demo mission's own)",
    )


def _print_section(title: str, values: dict[str, Any], stream: Any) -> None:
    stream.write(f"\n== {title} ==\n")
    for k, v in values.items():
        if isinstance(v, float):
            v = f"{v:,.1f}" if abs(v) >= 10 else f"{v:.3g}"
        stream.write(f"  {k:<42} {v}\n")
    stream.flush()


def _counts_ok(args: argparse.Namespace, names: tuple[str, ...]) -> bool:
    """Whether every count option in ``names`` is >= 1 (else the error, named, on stderr)."""
    for name in names:
        if getattr(args, name) < 1:
            cli_error("bench", f"--{name.replace('_', '-')} must be >= 1")
            return False
    return True


def _infotaxis_step(args: argparse.Namespace) -> dict:
    from plume_pilot.bench.infotaxis_step import bench_infotaxis_step

    return bench_infotaxis_step(args.infotaxis_flights)


def _field_flights(args: argparse.Namespace) -> dict:
    from plume_pilot.bench.field_flight import bench_field_flights

    return bench_field_flights(args.field_flights, args.field_seed)


def _infotaxis_speed(args: argparse.Namespace) -> dict:
    from plume_pilot.bench.infotaxis_speed import bench_infotaxis_speed

    return bench_infotaxis_speed(args.fields, args.fliers, repeats=args.infotaxis_repeats)


# The measurements that run alone (their option given): the option, the counts it needs
# >= 1, the section's title, the measurement.
_SOLO = (
    ("infotaxis_step", ("infotaxis_flights",), "the pilot's step with infotaxis", _infotaxis_step),
    ("field_flights", ("field_flights",), "full-loop field flights", _field_flights),
    (
        "infotaxis_speed",
        ("fields", "fliers", "infotaxis_repeats"),
        "infotaxis in the experiments",
        _infotaxis_speed,
    ),
)
_COUNTS = (
    "fields",
    "fliers",
    "steps",
    "brute_steps",
    "dask_flights",
    "dask_repeats",
    "sweep_repeats",
    "campaign_dask_flights",
    "curve_repeats",
)


def run(args: argparse.Namespace) -> int:
    from plume_pilot.bench import peak_memory_mb

    if getattr(args, "soak", False):
        return _run_soak(args)
    for option, counts, title, measure in _SOLO:
        given = getattr(args, option, None)
        if given is not None and given is not False:  # a count of 0 is given (and refused)
            if not _counts_ok(args, counts):
                return 2
            _print_section(title, measure(args), sys.stdout)
            return 0
    if getattr(args, "vehicle_step", None):
        from plume_pilot.report.vehicle_step import write_step_figure

        sys.stdout.write(write_step_figure(args.vehicle_step))
        return 0
    if not _counts_ok(args, _COUNTS):
        return 2
    out = sys.stdout
    if _run_runner_and_sweep(args, out) != 0:
        return 2
    _run_curves_and_dask(args, out)
    _print_section("memory", peak_memory_mb(), out)
    if args.no_hooks:
        return 0
    return _run_hooks(out)


def _run_runner_and_sweep(args: argparse.Namespace, out: Any) -> int:
    from plume_common.dataconf import ConfigError
    from plume_pilot.bench import bench_runner, bench_sweep

    _print_section(
        "experiment runner", bench_runner(args.fields, args.fliers, args.steps, args.brute_steps), out
    )
    if args.no_sweep:
        return 0
    paper_dir = resources.resolve(args.paper_dir) if args.paper_dir else resources.paper_dir()
    kernels = ["compiled"] if args.no_numpy_sweep else ["numpy", "compiled"]
    walls: dict[str, Any] = {}  # kernel -> its sweep wall time, s
    try:
        for k in kernels:
            # The compiled run's outputs in DIR, the reference's in DIR/numpy_reference.
            keep = args.out / "numpy_reference" if args.out is not None and k == "numpy" else args.out
            repeats = args.sweep_repeats if k == "compiled" else 1
            res = bench_sweep(paper_dir, args.workers, keep, kernel=k, repeats=repeats)
            walls[k] = res.get("median sweep wall time (s)", res.get("sweep wall time (s)"))
            _print_section(f"full paper sweep, {k} kernel", res, out)
    except ConfigError as e:
        return cli_error("bench", str(e))
    if len(walls) > 1:
        _print_section(
            "full paper sweep: compiled vs numpy reference",
            {"speed-up (numpy wall / compiled median wall)": walls["numpy"] / walls["compiled"]},
            out,
        )
    return 0


def _run_curves_and_dask(args: argparse.Namespace, out: Any) -> None:
    from plume_pilot.bench.curves import FLIERS, cost_curves, curve_table
    from plume_pilot.bench.dask import bench_campaign_dask, bench_dask

    if args.curves is not None:
        rows = cost_curves(
            fliers=tuple(args.curve_fliers or FLIERS), out_dir=args.curves, repeats=args.curve_repeats
        )
        _print_section(f"cost curves (also {args.curves}/cost_curves.csv, .png)", curve_table(rows), out)
    if args.dask:
        _print_section(
            "Dask scaling (local cluster)", bench_dask(args.dask_flights, repeats=args.dask_repeats), out
        )
    if args.campaign_dask:
        _print_section(
            "Dask scaling, campaign (local cluster)",
            bench_campaign_dask(n_flights=args.campaign_dask_flights, repeats=args.dask_repeats),
            out,
        )


def _run_hooks(out: Any) -> int:
    """The other subsystems' sections; 1 if one failed (each failure shown, none hiding the rest)."""
    from plume_pilot.bench import SECTIONS

    ok = True
    for title, section in SECTIONS:
        try:
            values = section()
        except Exception as e:  # noqa: BLE001 - a failing section must not hide the others
            ok = False
            values = {"error": f"{type(e).__name__}: {e}"}
        _print_section(title, values, out)
    return 0 if ok else 1


def _run_soak(args: argparse.Namespace) -> int:
    import tempfile

    from plume_pilot.bench.soak import SoakConfig, run_soak

    try:
        cfg = SoakConfig(
            frames=args.frames,
            flights=args.flights,
            unsigned=args.unsigned_commands,
            seed=args.soak_seed,
            max_mission_time_s=args.soak_max_time,
        )
    except ValueError as e:
        return cli_error("bench", str(e))
    out = args.out if args.out is not None else Path(tempfile.mkdtemp(prefix="plume-soak-"))
    print(f"soak: results in {out}/soak.json and {out}/flights.csv", flush=True)
    res = run_soak(cfg, out, progress=lambda line: print(line, flush=True))
    print(f"soak: {'all figures reached' if res['ok'] else 'FAILED'} ({res['wall_s']:.0f} s)", flush=True)
    return 0 if res["ok"] else 1
