"""``plume-pilot campaign``: many full-loop SITL flights over a grid, judged by ground truth
(library: ``plume_pilot.campaign``)."""

from __future__ import annotations

import argparse
import functools
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from plume_common import resources
from plume_pilot.cli.common import BUNDLED, HelpFormatter, cli_error

if TYPE_CHECKING:  # the campaign package loads only when a campaign runs
    from plume_pilot.campaign.spec import Campaign
    from plume_pilot.running.dask_backend import DaskBackend

# How long --scheduler waits for the scheduler to answer before it is an error, s.
_CONNECT_TIMEOUT_S = 5.0


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "campaign",
        help="fly N full-loop SITL flights over a grid and judge them by ground truth",
        description="Fly the real pilot (MAVLink over loopback UDP) against SITL subprocesses, W at a "
        "time, over the grid of a campaign file (missions/campaign/*.yaml); each world is also flown "
        "by an ideal vehicle and the straight-upwind baseline. Writes DIR/flights.csv (a row per "
        "flight, as they finish), DIR/summary.json, DIR/summary.md and figures. An interrupted "
        "campaign keeps its finished flights; --resume completes it. Exit codes: 0 done, 2 bad "
        "input (a DIR that already holds a campaign too, unless --resume or --force), 3 a file "
        "that could not be written (disk full; the finished flights are kept), 130 interrupted.",
        formatter_class=HelpFormatter,
    )
    p.add_argument(
        "file", metavar="FILE", help="campaign YAML; " + BUNDLED.format(example="campaign/demo.yaml")
    )
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument("--flights", type=int, default=None, metavar="N", help="flights (default: the file's)")
    p.add_argument(
        "--workers", type=int, default=None, metavar="W", help="flights flown at once (default: 1)"
    )
    p.add_argument(
        "--seed", type=int, default=None, metavar="S", help="first world seed (default: the file's)"
    )
    p.add_argument("--resume", action="store_true", help="complete an interrupted campaign in DIR")
    p.add_argument(
        "--force",
        action="store_true",
        help="replace the campaign DIR already holds (its files only; a DIR holding one is "
        "otherwise refused)",
    )
    p.add_argument(
        "--sitl-mode",
        choices=("auto", "lockstep", "speed"),
        default=None,
        help="how the SITLs run (default: the file's sitl.mode; auto = lockstep where supported)",
    )
    p.add_argument(
        "--speed", type=float, default=None, help="SITL speed-up in speed mode (default: the file's)"
    )
    p.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDR",
        help="fly on the Dask cluster whose scheduler is at ADDR (tcp://HOST:8786; needs the dask "
        "extra on every machine), each flight a task on a worker, its logs brought back to DIR; "
        "default: local worker processes. The same flights give the same results",
    )
    p.add_argument(
        "--pilot-backend",
        choices=("pymavlink", "mavsdk"),
        default=None,
        help="the pilot's vehicle backend for the full-loop flights, as fly --backend "
        "(default: the file's pilot_backend, else pymavlink); mavsdk needs the mavsdk extra "
        "(free-running at most 4x; lockstep at any speed)",
    )
    p.set_defaults(func=run)


_error = functools.partial(cli_error, "campaign")


def _checked(args: argparse.Namespace) -> str | None:
    """What is wrong with the options (None: nothing)."""
    if args.workers is not None and args.workers < 1:
        return f"--workers must be >= 1, got {args.workers}"
    if args.scheduler is not None and args.workers is not None:
        return "--workers and --scheduler exclude each other (a cluster has its own workers)"
    if args.flights is not None and args.flights < 1:
        return f"--flights must be >= 1, got {args.flights}"
    if args.seed is not None and args.seed < 0:
        return f"--seed must be >= 0, got {args.seed}"
    if args.speed is not None and not (math.isfinite(args.speed) and args.speed > 0):
        return f"--speed must be > 0, got {args.speed}"
    return None


def _prepared(args: argparse.Namespace, out: Path, backend: object) -> str | None:
    """``out`` claimed and made; what went wrong (None: nothing)."""
    from plume_common.dataconf import ConfigError
    from plume_pilot.campaign.store import claim_out

    try:
        claim_out(out, resume=args.resume, force=args.force)
    except (ConfigError, OSError) as e:
        return str(e) if isinstance(e, ConfigError) else f"--out {out}: {e.strerror or e}"
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        return f"--out {out}: cannot create the directory ({e.strerror or e})"
    return None


def _pilot_backend_checked(args: argparse.Namespace, campaign: Campaign) -> str | None:
    """Why the campaign's pilot backend cannot fly as asked (None: it can)."""
    from plume_pilot.campaign.flights import resolve_sitl_mode
    from plume_pilot.campaign.spec import pilot_backend_refusal

    spec = campaign.spec
    if spec.pilot_backend == "mavsdk":
        from plume_pilot.vehicle.mavsdk.vehicle import import_mavsdk

        try:
            import_mavsdk()
        except ImportError as e:
            return f"pilot_backend mavsdk: {e}"
    mode = resolve_sitl_mode(args.sitl_mode or spec.sitl.mode)
    speed = spec.sitl.speed if args.speed is None else args.speed
    bad = pilot_backend_refusal(spec.pilot_backend, mode, speed)
    if bad:
        where = "the file's sitl, or --sitl-mode / --speed"
        return f"{campaign.source}: pilot_backend {spec.pilot_backend}: {bad} ({where})"
    return None


def _loaded(args: argparse.Namespace) -> Campaign | str:
    """The campaign the arguments name, or the error's text."""
    from plume_common.dataconf import ConfigError
    from plume_pilot.campaign import load_campaign

    bad = _checked(args)
    if bad:
        return bad
    try:
        campaign = load_campaign(
            resources.resolve(args.file),
            flights=args.flights,
            seed=args.seed,
            pilot_backend=args.pilot_backend,
        )
    except ConfigError as e:
        return str(e)
    return _pilot_backend_checked(args, campaign) or campaign


def _cluster(args: argparse.Namespace) -> DaskBackend | str | None:
    """The Dask cluster ``--scheduler`` names, connected (None without it), or the error's text."""
    if args.scheduler is None:
        return None
    from plume_pilot.running.dask_backend import DaskBackend

    backend = None
    try:
        backend = DaskBackend(args.scheduler, connect_timeout_s=_CONNECT_TIMEOUT_S)
        backend.n_workers()
    except (OSError, RuntimeError, ValueError) as e:
        if backend is not None:
            backend.close()
        return f"--scheduler {args.scheduler!r}: {e}"
    return backend


def run(args: argparse.Namespace) -> int:
    from plume_common.dataconf import ConfigError
    from plume_pilot.campaign.run import run_campaign

    campaign = _loaded(args)
    if isinstance(campaign, str):
        return _error(campaign)
    backend = _cluster(args)
    if isinstance(backend, str):
        return _error(backend)
    out = Path(args.out)
    try:
        bad = _prepared(args, out, backend)
        if bad:
            return _error(bad)
        d = run_campaign(
            campaign,
            out,
            workers=args.workers or 1,
            resume=args.resume,
            sitl_mode=args.sitl_mode,
            speed=args.speed,
            backend=backend,
        )
    except KeyboardInterrupt as e:
        # Ctrl-C, or the runner's own report of SIGINT/SIGTERM (a KeyboardInterrupt too).
        print(f"plume-pilot campaign: {str(e) or 'interrupted'}", file=sys.stderr)
        return 130
    except (ConfigError, ValueError) as e:
        return _error(str(e))
    except OSError as e:
        # A file that could not be written (disk full): not bad input; what finished is kept.
        return _error(
            f"{e.filename or out}: {e.strerror or e}: the finished flights in {out} were kept; "
            "free some space, then the same command with --resume completes the campaign",
            3,
        )
    finally:
        if backend is not None:
            backend.close()
    print(f"done: {d}", file=sys.stderr)
    for line in headline(d):
        print(f"  {line}", file=sys.stderr)
    return 0


def _rate(rate: float | None, ci: list[float] | None) -> str:
    return "-" if rate is None or ci is None else f"{rate:.2f} [{ci[0]:.2f}, {ci[1]:.2f}]"


def headline(out: Path) -> list[str]:
    """The console's summary of a finished campaign in ``out``: the full loop's arrival
    classes, its success at each radius beside the straight-upwind baseline's (Wilson 95 %)
    and their paired difference (bootstrap 95 %), and the files written."""
    import json

    from plume_pilot.campaign.store import baseline_kind

    lines = []
    try:
        s = json.loads((out / "summary.json").read_text())
    except (OSError, ValueError) as e:
        lines.append(f"no summary ({out / 'summary.json'}: {getattr(e, 'strerror', None) or e})")
    else:
        a = s["arrival"]
        lines.append(
            f"arrival (the pilot's claim, judged by the truth): {a['correct']} correct, {a['false']} false, "
            f"{a['missed']} missed, {a['none']} none, of {s['flights']} flights"
        )
        base = baseline_kind(s["kinds"])
        which = "straight upwind (SITL)" if base == "upwind_sitl" else "straight upwind"
        upwind = s["kinds"][base]
        for key, rate in s["success"].items():
            d = s[f"full_minus_{base}"][key]
            diff = (
                "-"
                if d["difference"] is None
                else f"{d['difference']:+.2f} [{d['ci95'][0]:+.2f}, {d['ci95'][1]:+.2f}]"
            )
            lines.append(
                f"success r={key} m: full loop {_rate(rate, s['success_ci95'][key])}, {which} "
                f"{_rate(upwind['success'].get(key), upwind['success_ci95'].get(key))} (Wilson 95 %); "
                f"full loop - upwind {diff} (paired bootstrap 95 %)"
            )
    names = [n for n in ("summary.md", "summary.json", "flights.csv") if (out / n).exists()]
    names += sorted(f.name for f in out.glob("*.png"))
    lines.append(f"files: {', '.join(names)}")
    return lines
