"""``plume-pilot experiment``: run paper experiment files (library: ``plume_pilot.experiment``)."""

from __future__ import annotations

import argparse
import functools
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from plume_common import resources
from plume_pilot.cli.common import BUNDLED, DISK_FULL, HelpFormatter, cli_error

if TYPE_CHECKING:  # the Dask backend loads only with --scheduler
    from plume_pilot.running.dask_backend import DaskBackend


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


_error = functools.partial(cli_error, "experiment")


def _checked(args: argparse.Namespace) -> list | int:
    """The experiment files loaded, or the exit code of what is wrong with the call."""
    from plume_common.dataconf import ConfigError
    from plume_pilot.experiment import load_spec

    if args.workers is not None and args.workers < 1:
        return _error(f"--workers must be >= 1, got {args.workers}")
    if args.seed is not None and args.seed < 0:
        return _error(f"--seed must be >= 0, got {args.seed}")
    try:
        loaded = [load_spec(resources.resolve(f)) for f in args.files]
    except ConfigError as e:
        return _error(str(e))
    names = [s.name for s, _ in loaded]
    if len(set(names)) != len(names):
        return _error(f"experiment names must differ, got {names}")
    if args.scheduler is not None and args.workers is not None:
        return _error("--workers and --scheduler exclude each other (a cluster has its own)")
    return loaded


def _claimed(args: argparse.Namespace, out: Path, loaded: list) -> int:
    """0 once ``out`` is this run's (a plume-stats measurement writes its own three files)."""
    from plume_common.dataconf import ConfigError
    from plume_pilot.experiment.store import claim_out

    if args.plume_stats:
        return 0
    names = [s.name for s, _ in loaded]
    try:
        claim_out(out, None if len(loaded) == 1 else names, resume=args.resume, force=args.force)
    except ConfigError as e:
        return _error(str(e))
    except OSError as e:
        return _error(f"--out {out}: {e.strerror or e}")
    return 0


def _backend(args: argparse.Namespace) -> tuple[DaskBackend | None, int]:
    """The Dask cluster at ``--scheduler`` (None: local workers), or the exit code."""
    from plume_pilot.running.dask_backend import DaskBackend

    if not args.scheduler:
        return None, 0
    backend = DaskBackend(args.scheduler)
    try:
        n = backend.n_workers()
    except (OSError, RuntimeError, ValueError) as e:
        backend.close()
        return None, _error(f"--scheduler {args.scheduler}: {e}")
    print(f"dask scheduler {args.scheduler}: {n} workers", file=sys.stderr)
    return backend, 0


def run(args: argparse.Namespace) -> int:
    from plume_common.dataconf import ConfigError
    from plume_pilot import report

    loaded = _checked(args)
    if isinstance(loaded, int):
        return loaded
    out = Path(args.out)
    rc = _claimed(args, out, loaded)
    if rc:
        return rc
    backend, rc = _backend(args)
    if rc:
        return rc
    dirs: list[Path] = []
    where = [out]  # the directory being written, for the messages
    combined = None
    try:
        combined = _run_files(args, loaded, out, backend, dirs, where)
    except KeyboardInterrupt as e:
        # Ctrl-C, or the runner's own report of SIGINT/SIGTERM (a KeyboardInterrupt too).
        print(
            f"{str(e) or 'interrupted'}: the finished batches in {where[0]} were kept; the same command "
            "with --resume completes the run",
            file=sys.stderr,
        )
        return 130
    except ConfigError as e:
        return _error(str(e))
    except OSError as e:
        return _os_failure(e, where[0], out, args.plume_stats)
    finally:
        if backend is not None:
            backend.close()
    if len(dirs) > 1 and not args.plume_stats:
        (combined or report.CombinedReport(out)).finish(dirs)
    print(f"done: {out}", file=sys.stderr)
    return 0


def _run_files(
    args: argparse.Namespace, loaded: list, out: Path, backend: DaskBackend | None, dirs: list, where: list
):  # noqa: ANN202
    """Measure (``--plume-stats``) or run every file; returns the combined report of several."""
    from plume_pilot import report
    from plume_pilot.experiment import run_experiment, run_experiments

    for spec, groups in loaded:
        d = where[0] = out if len(loaded) == 1 else out / spec.name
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
    if args.plume_stats:
        return None
    kw = {"workers": args.workers, "seed": args.seed, "resume": args.resume, "backend": backend}
    if len(loaded) == 1:
        run_experiment(loaded[0][0], loaded[0][1], dirs[0], **kw)
        return None
    # One pool for all the files: a file's batches start while another's finish, and the
    # report over all of them draws each figure once its inputs are in.
    where[0] = out
    combined = report.CombinedReport(out)
    items = [(s, g, di) for (s, g), di in zip(loaded, dirs, strict=True)]
    run_experiments(items, on_reported=combined.add, **kw)
    return combined


def _os_failure(e: OSError, d: Path, out: Path, plume_stats: bool) -> int:
    if e.errno in DISK_FULL and plume_stats:
        return _error(f"{e.filename or d}: {e.strerror}", 3)
    if e.errno in DISK_FULL:  # not bad input: what was finished is kept, resume completes it
        return _error(
            f"{e.filename or d}: {e.strerror}: the finished batches in {d} were kept; free some "
            "space, then the same command with --resume completes the run",
            3,
        )
    return _error(f"{out}: {e.strerror or e}")
