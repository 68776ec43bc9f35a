"""``plume-pilot experiment``: run paper experiment files (library: ``plume_pilot.experiment``)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from plume_common import resources
from plume_pilot.cli.common import BUNDLED, DISK_FULL, HelpFormatter


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "experiment",
        help="run a paper experiment (Monte-Carlo fliers in the puff plume)",
        description="Run one or more experiment files (missions/paper/*.yaml). With one FILE the "
        "outputs go to DIR; with several, to DIR/<name>/ each, plus DIR/REPRODUCTION.md "
        "and the combined Fig. 7. Exit codes: 0 done, 2 bad input, 3 a disk full (the finished "
        "batches are kept; --resume completes the run), 130 interrupted.",
        formatter_class=HelpFormatter,
    )
    p.add_argument(
        "files",
        nargs="+",
        metavar="FILE",
        help="experiment YAML file(s); "
        + BUNDLED.format(example="missions/paper/ti_sweep.yaml or paper/ti_sweep.yaml"),
    )
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument(
        "--workers", type=int, default=None, metavar="N", help="worker processes (default: all cores)"
    )
    p.add_argument("--seed", type=int, default=None, metavar="S", help="root seed (default: the file's seed)")
    p.add_argument("--resume", action="store_true", help="complete an interrupted run in DIR")
    p.add_argument(
        "--force",
        action="store_true",
        help="replace the run DIR already holds (its files only; a DIR holding one is otherwise refused)",
    )
    p.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDR",
        help="run the batches on the Dask cluster whose scheduler is at ADDR (tcp://HOST:8786; "
        "needs the dask extra); default: local worker processes. Results are the same bytes",
    )
    p.add_argument(
        "--plume-stats",
        action="store_true",
        help="fly nothing: measure each group's world instead (virtual plume half width, and on the "
        "axis at 2/5/10/20 m the share of time odour is detected and the median detection episode) "
        "into DIR/plume_stats.{md,csv,json}",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from plume_common.dataconf import ConfigError
    from plume_pilot import report
    from plume_pilot.experiment import load_spec, run_experiment, run_experiments
    from plume_pilot.experiment.store import claim_out
    from plume_pilot.running.dask_backend import DaskBackend

    if args.workers is not None and args.workers < 1:
        print(f"plume-pilot experiment: error: --workers must be >= 1, got {args.workers}", file=sys.stderr)
        return 2
    if args.seed is not None and args.seed < 0:
        print(f"plume-pilot experiment: error: --seed must be >= 0, got {args.seed}", file=sys.stderr)
        return 2
    try:
        loaded = [load_spec(resources.resolve(f)) for f in args.files]
    except ConfigError as e:
        print(f"plume-pilot experiment: error: {e}", file=sys.stderr)
        return 2
    names = [s.name for s, _ in loaded]
    if len(set(names)) != len(names):
        print(f"plume-pilot experiment: error: experiment names must differ, got {names}", file=sys.stderr)
        return 2
    if args.scheduler is not None and args.workers is not None:
        print(
            "plume-pilot experiment: error: --workers and --scheduler exclude each other "
            "(a cluster has its own)",
            file=sys.stderr,
        )
        return 2
    out = Path(args.out)
    if not args.plume_stats:  # a measurement, not a run: its own three files
        try:
            claim_out(out, None if len(loaded) == 1 else names, resume=args.resume, force=args.force)
        except ConfigError as e:
            print(f"plume-pilot experiment: error: {e}", file=sys.stderr)
            return 2
        except OSError as e:
            print(f"plume-pilot experiment: error: --out {out}: {e.strerror or e}", file=sys.stderr)
            return 2
    dirs = []
    d = out
    backend = None
    combined = None
    if args.scheduler:
        backend = DaskBackend(args.scheduler)
        try:
            n = backend.n_workers()
        except (OSError, RuntimeError, ValueError) as e:
            backend.close()
            print(f"plume-pilot experiment: error: --scheduler {args.scheduler}: {e}", file=sys.stderr)
            return 2
        print(f"dask scheduler {args.scheduler}: {n} workers", file=sys.stderr)
    try:
        for spec, groups in loaded:
            d = out if len(loaded) == 1 else out / spec.name
            print(
                f"experiment {spec.name}: {len(groups)} groups x {spec.n_fields} fields x "
                f"{spec.fliers_per_field} fliers -> {d}",
                file=sys.stderr,
            )
            if args.plume_stats:
                from plume_pilot.experiment.plume_stats import write_plume_stats

                write_plume_stats(
                    d,
                    spec,
                    groups,
                    spec.seed if args.seed is None else args.seed,
                    progress=lambda m: print(m, file=sys.stderr, flush=True),
                )
            dirs.append(d)
        if not args.plume_stats:
            kw = {"workers": args.workers, "seed": args.seed, "resume": args.resume, "backend": backend}
            if len(loaded) == 1:
                run_experiment(loaded[0][0], loaded[0][1], dirs[0], **kw)
            else:
                # One pool for all the files: a file's batches start while another's finish,
                # and the report over all of them draws each figure once its inputs are in.
                d = out
                combined = report.CombinedReport(out)
                items = [(s, g, di) for (s, g), di in zip(loaded, dirs, strict=True)]
                run_experiments(items, on_reported=combined.add, **kw)
    except KeyboardInterrupt as e:
        # Ctrl-C, or the runner's own report of SIGINT/SIGTERM (a KeyboardInterrupt too).
        print(
            f"{str(e) or 'interrupted'}: the finished batches in {d} were kept; the same command "
            "with --resume completes the run",
            file=sys.stderr,
        )
        return 130
    except ConfigError as e:
        print(f"plume-pilot experiment: error: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        if e.errno in DISK_FULL and args.plume_stats:
            print(f"plume-pilot experiment: error: {e.filename or d}: {e.strerror}", file=sys.stderr)
            return 3
        if e.errno in DISK_FULL:  # not bad input: what was finished is kept, resume completes it
            print(
                f"plume-pilot experiment: error: {e.filename or d}: {e.strerror}: the finished "
                f"batches in {d} were kept; free some space, then the same command with --resume "
                "completes the run",
                file=sys.stderr,
            )
            return 3
        print(f"plume-pilot experiment: error: {out}: {e.strerror or e}", file=sys.stderr)
        return 2
    finally:
        if backend is not None:
            backend.close()
    if len(dirs) > 1 and not args.plume_stats:
        (combined or report.CombinedReport(out)).finish(dirs)
    print(f"done: {out}", file=sys.stderr)
    return 0
