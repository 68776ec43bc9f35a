"""The robustness soak: junk into the SITL and the pilot during a flight, many
lockstep flights in a row, and a signed SITL against unsigned commands. Library only (the
command line is ``plume-pilot bench --soak``).

Every flight is a lockstep flight (``plume-pilot sitl --lockstep``), so it is a function of
the seed alone and a figure never depends on the machine's load:

* **junk**: per autopilot, a clean flight, then the same seeded flight with junk datagrams
  (:mod:`sim.sitl.fuzz`: random bytes, truncated and bit-flipped frames, valid-CRC
  MAVLink 1/2 frames with random fields from a stranger) sent from a third socket to the
  SITL's port and to the pilot's port. The junk is paced by the pilot's vehicle time (a
  fixed number per vehicle second, sent from the pilot's thread), so what waits unread in
  a socket stays bounded whatever the load. Lost valid frames are counted from the
  MAVLink sequence numbers of the two parties (every frame sent carries the next one): at
  the pilot, of the autopilot's frames it applied; at the SITL, of the pilot's frames.
  The outcome is unchanged when the trajectory log, every truth record and the pilot's
  outcome equal the clean flight's.
* **flights**: ``flights`` consecutive lockstep flights (seeds ``seed``, ``seed + 1``, ...,
  autopilots in turn) of a scenario that injects no fault: no failsafe may occur.
* **signing**: per autopilot, a signed SITL flown by the signed pilot while unsigned (and
  wrongly signed) commands are sent to it as the pilot and as a ground station: every one
  must be rejected (the SITL's ``rx_rejected_signature`` counts them) and the flight be
  the clean flight.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import math
import random
import shutil
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from plume_common import resources
from plume_pilot.bundled_sitl import LOCKSTEP_IDLE_S, load_scenario
from plume_pilot.flight import FlightResult, fly_mission
from plume_pilot.mission import Mission, load_mission
from plume_pilot.threshold import mission_in_world
from plume_pilot.vehicle.mavlink import MavlinkVehicle
from sim.sitl.fuzz import Junk, pilot_templates, sitl_templates, unsigned_commands
from sim.sitl.process import SitlProcess, read_truth

PILOT_ID = (245, 191)  # MavlinkVehicle's default source system / component
SITL_ID = (1, 1)
FLIGHT_FIELDS = (
    "phase", "autopilot", "seed", "outcome", "reason", "t_s", "failsafes", "pilot_frames",
    "pilot_lost", "sitl_frames_from_pilot", "sitl_lost", "junk_to_sitl", "junk_to_pilot",
    "unsigned_sent", "rx_rejected_signature", "lockstep_idle", "idle_first_t_s", "pilot_end_t_s",
    "closest_approach_m", "sitl_exit", "crash", "wall_s",
)  # fmt: skip


@dataclass(frozen=True)
class SoakConfig:
    """What the soak flies. ``frames``: junk datagrams over the junk flights (half to each
    autopilot's flight, half of that to the SITL and half to the pilot); ``flights``:
    consecutive lockstep flights; ``unsigned``: unsigned commands over the signed flights.
    ``max_mission_time_s`` shortens the mission (None: the mission's own)."""

    frames: int = 100_000
    flights: int = 50
    unsigned: int = 5_000
    seed: int = 2026
    scenario: Path | None = None
    mission: Path | None = None
    max_mission_time_s: float | None = None
    autopilots: tuple[str, ...] = ("px4", "ardupilot")
    connect_timeout_s: float = 30.0

    def __post_init__(self) -> None:
        for name in ("frames", "flights", "unsigned"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name}: must be >= 0, got {getattr(self, name)}")
        if not self.autopilots or set(self.autopilots) - {"px4", "ardupilot"}:
            raise ValueError(f"autopilots: px4 and/or ardupilot, got {self.autopilots}")
        if self.max_mission_time_s is not None and not self.max_mission_time_s > 0:
            raise ValueError(f"max_mission_time_s: must be > 0, got {self.max_mission_time_s}")


class Injector:
    """Sends junk datagrams from its own socket: ``rate_per_s`` per vehicle second to each
    target, when the pilot's vehicle time advances. A target's port is a number or a
    callable asked at the first send (the pilot's udpout port exists once it has sent)."""

    def __init__(self, rate_per_s: float, limit: int | None = None) -> None:
        self.rate_per_s = rate_per_s
        self.limit = limit  # per target
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.targets: list[list] = []  # [port or callable, make]
        self.sent: list[int] = []
        self.send_errors = 0
        self._t0: float | None = None

    def add(self, port: int | Callable[[], int | None], make: Callable[[], bytes]) -> None:
        self.targets.append([port, make])
        self.sent.append(0)

    def __call__(self, t_s: float) -> None:
        if self._t0 is None:
            self._t0 = t_s
            for tg in self.targets:
                port = tg[0]() if callable(tg[0]) else tg[0]
                if not port:
                    raise RuntimeError("soak injector: the target has no port yet")
                tg[0] = port
        due = int((t_s - self._t0) * self.rate_per_s)
        if self.limit is not None:
            due = min(due, self.limit)
        for i, (port, make) in enumerate(self.targets):
            while self.sent[i] < due:
                self.sent[i] += 1
                try:
                    self.sock.sendto(make(), ("127.0.0.1", port))
                except OSError:
                    self.send_errors += 1

    def close(self) -> None:
        self.sock.close()


def _junk(seed: int, templates: list[bytes]) -> tuple[Junk, Callable[[], bytes]]:
    j = Junk(random.Random(seed), templates, protected=(SITL_ID, PILOT_ID))
    return j, lambda: j.next()[1]


def _mission(cfg: SoakConfig, scenario: Path) -> Mission:
    m = load_mission(resources.resolve(cfg.mission) if cfg.mission else resources.demo_mission())
    if cfg.max_mission_time_s is not None:
        m = dataclasses.replace(m, max_mission_time_s=float(cfg.max_mission_time_s))
    return mission_in_world(m, load_scenario(scenario).world)


def fly_lockstep(
    mission: Mission,
    scenario: Path,
    workdir: Path,
    *,
    autopilot: str,
    seed: int,
    signing_key: bytes | None = None,
    junk: Callable[[int, MavlinkVehicle], Injector | None] | None = None,
    connect_timeout_s: float = 30.0,
) -> dict:
    """One lockstep flight; every process and socket it starts is stopped before it
    returns. ``junk(sitl_port, vehicle)`` may return an :class:`Injector` (paced by the
    vehicle's time). Returns the record the figures are made of."""
    workdir.mkdir(parents=True, exist_ok=True)
    w0 = time.monotonic()
    truth_path = workdir / "truth.jsonl"
    sitl = SitlProcess(
        scenario,
        url="udpin:127.0.0.1:0",
        lockstep=True,
        idle_s=LOCKSTEP_IDLE_S,
        port_file=workdir / "sitl.port",
        autopilot=autopilot,
        seed=seed,
        truth=truth_path,
        log=workdir / "sitl.log",
        signing_key=signing_key.hex() if signing_key is not None else None,
    )
    injector = None
    crash = ""
    res = None
    with sitl:
        port = sitl.wait_port(connect_timeout_s)
        vehicle = MavlinkVehicle(f"udpout:127.0.0.1:{port}", lockstep=True, signing_key=signing_key)
        try:
            vehicle.open()
            injector = junk(port, vehicle) if junk is not None else None
            vehicle.on_vehicle_time = injector
            res = fly_mission(
                mission, vehicle, workdir / "flight", quiet=True, connect_timeout_s=connect_timeout_s
            )
        except Exception as e:  # noqa: BLE001 - a crash is a figure, not the end of the soak
            crash = f"{type(e).__name__}: {e}"
        finally:
            vehicle.close()
            if injector is not None:
                injector.close()
        rc = sitl.stop()
    return _record(autopilot, seed, res, crash, vehicle, injector, rc, workdir, w0)


def _record(
    autopilot: str,
    seed: int,
    res: FlightResult | None,
    crash: str,
    vehicle: MavlinkVehicle,
    injector: Injector | None,
    rc: int | None,
    workdir: Path,
    w0: float,
) -> dict:
    """The flight's record from the pilot's result and counters and the SITL's truth; a
    flight that ended without a crash but with receiver, stream or handler errors, or a
    SITL that did not exit 0, is a crash too."""
    truth_path = workdir / "truth.jsonl"
    states, events, final = read_truth(truth_path)
    final = final or {}
    link = final.get("link", {})
    from_pilot = link.get("rx_sources", {}).get(f"{PILOT_ID[0]}:{PILOT_ID[1]}", {"frames": 0, "lost": 0})
    rx = vehicle.rx_stats
    counters = final.get("counters", {})
    if not crash and (vehicle.rx_errors or vehicle.stream_errors):
        crash = f"pilot receiver/stream errors: {vehicle.last_rx_error or vehicle.last_stream_error}"
    if not crash and final.get("counters", {}).get("handler_errors", 0):
        crash = "SITL handler errors"
    if not crash and rc != 0:
        crash = f"SITL exit {rc}"
    traj = workdir / "flight" / "trajectory.csv"
    return {
        "autopilot": autopilot,
        "seed": seed,
        "outcome": res.summary["outcome"] if res else "crash",
        "reason": res.summary["reason"] if res else crash,
        "t_s": final.get("t_s"),
        "failsafes": final.get("failsafes", []),
        "pilot_frames": rx["frames"],
        # PX4 answers every SET_GPS_GLOBAL_ORIGIN with GPS_GLOBAL_ORIGIN, whoever it is
        # addressed to (CONTRACT.md "Local frame"): frames junk may add without being obeyed.
        "origin_answers_max": (
            counters.get("rx_origin_other_target", 0) + counters.get("rx_origin_refused", 0)
            if autopilot == "px4"
            else 0
        ),
        "pilot_lost": rx["lost"],
        "pilot_bad_frames": rx["bad_frames"] + rx["unknown_msgid"],
        "sitl_frames_from_pilot": from_pilot["frames"],
        "sitl_lost": from_pilot["lost"],
        "sitl_bad_frames": link.get("rx_bad_frames", 0),
        "rx_rejected_signature": link.get("rx_rejected_signature", 0),
        # Steps the SITL ran at 1x without the pilot's echoes (a pilot starved > LOCKSTEP_IDLE_S wall):
        # where the first stretch began, and when the pilot's mission ended.
        "lockstep_idle": link.get("lockstep_idle", 0),
        "idle_first_t_s": next((e["t_s"] for e in events if e["event"] == "lockstep_idle"), None),
        "pilot_end_t_s": res.summary["times_s"]["end"] if res else None,
        "closest_approach_m": final.get("closest_approach_m"),
        "sitl_exit": rc,
        "crash": crash,
        "wall_s": round(time.monotonic() - w0, 2),
        # The flight itself, to compare: the pilot's log and every truth record.
        "trajectory_sha256": hashlib.sha256(traj.read_bytes()).hexdigest() if traj.exists() else None,
        "truth_sha256": hashlib.sha256(
            json.dumps(
                [states, events, {k: v for k, v in final.items() if k not in ("link", "counters")}]
            ).encode()
        ).hexdigest(),
        "injector": injector,
    }


def _median(xs: list) -> float | None:
    v = sorted(x for x in xs if x is not None)
    return None if not v else (v[len(v) // 2] + v[(len(v) - 1) // 2]) / 2


def _same_flight(a: dict, b: dict) -> bool:
    keys = ("outcome", "reason", "t_s", "trajectory_sha256", "truth_sha256")
    return all(a[k] == b[k] for k in keys) and a["trajectory_sha256"] is not None


class Soak:
    """Runs the phases, writing ``out/soak.json`` (rewritten after each phase) and
    ``out/flights.csv`` (a row per flight, as flown); ``progress`` gets a line per phase."""

    def __init__(self, cfg: SoakConfig, out: Path, progress: Callable[[str], None] = print) -> None:
        self.cfg = cfg
        self.out = Path(out)
        self.out.mkdir(parents=True, exist_ok=True)
        self.progress = progress
        self.scenario = resources.resolve(cfg.scenario) if cfg.scenario else resources.demo_scenario()
        self.mission = _mission(cfg, self.scenario)
        self.work = self.out / "flights"
        self.result: dict = {
            "config": {k: str(v) if isinstance(v, Path) else v for k, v in dataclasses.asdict(cfg).items()}
        }
        self.clean: dict[str, dict] = {}
        self._csv = self.out / "flights.csv"
        with self._csv.open("w", newline="") as f:
            csv.writer(f).writerow(FLIGHT_FIELDS)

    def _fly(self, phase: str, n: int, **kw) -> dict:
        wd = self.work / f"{phase}-{n:03d}-{kw['autopilot']}"
        rec = fly_lockstep(
            self.mission, self.scenario, wd, connect_timeout_s=self.cfg.connect_timeout_s, **kw
        )
        inj = rec.pop("injector")
        rec["junk_t0_s"] = inj._t0 if inj is not None else None
        rec["junk_to_sitl"], rec["junk_to_pilot"] = (
            (inj.sent + [0, 0])[:2] if inj and phase == "junk" else (0, 0)
        )
        rec["unsigned_sent"] = inj.sent[0] if inj and phase == "signing" else 0
        rec["phase"] = phase
        with self._csv.open("a", newline="") as f:
            csv.writer(f).writerow(
                [json.dumps(rec[k]) if isinstance(rec[k], list) else rec[k] for k in FLIGHT_FIELDS]
            )
        if not rec["crash"]:
            shutil.rmtree(wd, ignore_errors=True)  # kept only to look into a crash
        return rec

    def _save(self) -> None:
        tmp = self.out / "soak.json.tmp"
        tmp.write_text(json.dumps(self.result, indent=2))
        tmp.replace(self.out / "soak.json")

    def _clean_flight(self, autopilot: str) -> tuple[dict, float]:
        """The flight without junk, and its vehicle seconds from connect to the end (an
        injector that sends nothing records when the junk would start)."""
        if autopilot not in self.clean:
            self.clean[autopilot] = self._fly(
                "clean",
                len(self.clean),
                autopilot=autopilot,
                seed=self.cfg.seed,
                junk=lambda *_: Injector(0.0),
            )
        c = self.clean[autopilot]
        return c, max(float(c["t_s"] or 0.0) - float(c["junk_t0_s"] or 0.0), 1.0)

    def junk(self) -> dict:
        """Junk into both ends during a flight, per autopilot, against its clean flight."""
        cfg = self.cfg
        per_flight = cfg.frames / len(cfg.autopilots)
        rows = []
        for i, ap in enumerate(cfg.autopilots):
            clean, dur_s = self._clean_flight(ap)
            junks: list[Junk] = []

            def make(
                port: int, vehicle: MavlinkVehicle, i: int = i, dur_s: float = dur_s, junks=junks
            ) -> Injector:
                # A little faster than even: the limit is reached just before the end.
                inj = Injector(1.02 * per_flight / 2 / dur_s, limit=math.ceil(per_flight / 2))
                js, jp = (
                    _junk(cfg.seed * 10 + 2 * i, pilot_templates(PILOT_ID)),
                    _junk(cfg.seed * 10 + 2 * i + 1, sitl_templates(SITL_ID, PILOT_ID)),
                )
                junks.extend([js[0], jp[0]])
                inj.add(port, js[1])
                inj.add(vehicle.link.local_port, jp[1])
                return inj

            r = self._fly("junk", i, autopilot=ap, seed=cfg.seed, junk=make)
            kinds = {k: sum(j.counts[k] for j in junks) for k in junks[0].counts} if junks else {}
            row = {
                "autopilot": ap,
                "junk_to_sitl": r["junk_to_sitl"],
                "junk_to_pilot": r["junk_to_pilot"],
                "junk_by_kind": kinds,
                "redrawn_still_valid": sum(j.redrawn for j in junks),
                "valid_frames_lost_at_pilot": r["pilot_lost"],
                "valid_frames_lost_at_sitl": r["sitl_lost"],
                "pilot_frames_clean_vs_junk": [clean["pilot_frames"], r["pilot_frames"]],
                "pilot_frames_answering_junk_max": r["origin_answers_max"],
                "sitl_frames_from_pilot_clean_vs_junk": [
                    clean["sitl_frames_from_pilot"],
                    r["sitl_frames_from_pilot"],
                ],
                "dropped_by_pilot": r["pilot_bad_frames"],
                "dropped_by_sitl": r["sitl_bad_frames"],
                "crash": r["crash"] or clean["crash"],
                "outcome_unchanged": _same_flight(clean, r),
                "outcome": r["outcome"],
            }
            row["ok"] = (
                not row["crash"]
                and row["outcome_unchanged"]
                and r["pilot_lost"] == 0
                and r["sitl_lost"] == 0
                and clean["pilot_lost"] == 0
            )
            rows.append(row)
        sent = sum(r["junk_to_sitl"] + r["junk_to_pilot"] for r in rows)
        ok = all(r["ok"] for r in rows) and bool(rows) and sent >= cfg.frames
        fig = {"frames_sent": sent, "frames_asked": cfg.frames, "per_autopilot": rows, "ok": ok}
        self._phase("junk", fig, f"{sent:,} junk datagrams; lost valid frames "
                    f"{sum(r['valid_frames_lost_at_pilot'] + r['valid_frames_lost_at_sitl'] for r in rows)}; "
                    f"outcome unchanged {sum(r['outcome_unchanged'] for r in rows)}/{len(rows)}")  # fmt: skip
        return fig

    def flights(self) -> dict:
        """``flights`` consecutive lockstep flights; a fault-free scenario: no failsafe."""
        cfg = self.cfg
        faults = dataclasses.asdict(load_scenario(self.scenario).faults)
        injected = {k: v for k, v in faults.items() if v not in (None, False, [], {})}
        bad, arrived, recs = [], 0, []
        for n in range(cfg.flights):
            ap = cfg.autopilots[n % len(cfg.autopilots)]
            r = self._fly("flights", n, autopilot=ap, seed=cfg.seed + n)
            recs.append(r)
            arrived += r["outcome"] == "arrived"
            if r["failsafes"] or r["crash"] or r["pilot_lost"] or r["sitl_lost"]:
                bad.append({k: r[k] for k in ("autopilot", "seed", "outcome", "failsafes", "crash")})
            if (n + 1) % 10 == 0:
                self.progress(f"soak: flights {n + 1}/{cfg.flights}, {len(bad)} with a failsafe or fault")
        fig = {
            "flights": cfg.flights,
            "scenario_faults": injected,
            "with_uninjected_failsafe_or_fault": bad,
            "arrived": arrived,
            "valid_frames_lost": sum(r["pilot_lost"] + r["sitl_lost"] for r in recs),
            "lockstep_idle_steps": sum(r["lockstep_idle"] for r in recs),
            # Flights not a function of the seed alone (an idle stretch before the mission end).
            "idle_during_flight": sum(
                r["idle_first_t_s"] is not None and r["idle_first_t_s"] < (r["pilot_end_t_s"] or 0.0)
                for r in recs
            ),
            "closest_approach_m_median": _median([r["closest_approach_m"] for r in recs]),
            "ok": not bad and not injected,
        }
        idle = fig["idle_during_flight"]
        self._phase("flights", fig, f"{cfg.flights} flights, {len(bad)} with an uninjected failsafe, "
                    f"{arrived} arrived, {idle} with a lockstep idle stretch")  # fmt: skip
        return fig

    def signing(self) -> dict:
        """A signed SITL, the signed pilot, unsigned commands: all rejected, same flight."""
        cfg = self.cfg
        key = hashlib.sha256(f"plume-pilot soak {cfg.seed}".encode()).digest()
        rows = []
        for i, ap in enumerate(cfg.autopilots):
            clean, dur_s = self._clean_flight(ap)
            n = cfg.unsigned / len(cfg.autopilots)

            def make(
                port: int, vehicle: MavlinkVehicle, i: int = i, dur_s: float = dur_s, n: float = n
            ) -> Injector:
                inj = Injector(1.02 * n / dur_s, limit=math.ceil(n))
                inj.add(port, unsigned_commands(PILOT_ID, cfg.seed * 10 + i))
                return inj

            r = self._fly("signing", i, autopilot=ap, seed=cfg.seed, signing_key=key, junk=make)
            sent, rejected = r["unsigned_sent"], r["rx_rejected_signature"]
            row = {
                "autopilot": ap,
                "unsigned_sent": sent,
                "rejected": rejected,
                "rejected_pct": 100.0 * rejected / sent if sent else None,
                "signed_pilot_outcome": r["outcome"],
                "same_flight_as_unsigned": _same_flight(clean, r),
                "crash": r["crash"],
            }
            row["ok"] = (
                not r["crash"] and rejected == sent and row["same_flight_as_unsigned"] and not r["failsafes"]
            )
            rows.append(row)
        fig = {"per_autopilot": rows, "ok": all(r["ok"] for r in rows) and bool(rows)}
        total = sum(r["unsigned_sent"] for r in rows)
        self._phase("signing", fig, f"{sum(r['rejected'] for r in rows):,}/{total:,} unsigned commands "
                    f"rejected; signed pilot flew the same flight "
                    f"{sum(r['same_flight_as_unsigned'] for r in rows)}/{len(rows)}")  # fmt: skip
        return fig

    def _phase(self, name: str, fig: dict, line: str) -> None:
        self.result[name] = fig
        self._save()
        self.progress(f"soak: {name}: {line}: {'ok' if fig['ok'] else 'FAILED'}")

    def run(self) -> dict:
        """All phases (a phase with nothing to do is skipped); ``result["ok"]``."""
        w0 = time.monotonic()
        if self.cfg.frames:
            self.junk()
        if self.cfg.flights:
            self.flights()
        if self.cfg.unsigned:
            self.signing()
        phases = [self.result[k] for k in ("junk", "flights", "signing") if k in self.result]
        self.result["ok"] = all(p["ok"] for p in phases)
        self.result["wall_s"] = round(time.monotonic() - w0, 1)
        self._save()
        return self.result


def run_soak(cfg: SoakConfig, out: Path, progress: Callable[[str], None] = print) -> dict:
    """Run the soak (see the module docstring); the result is also in ``out/soak.json``."""
    return Soak(cfg, out, progress).run()
