"""What the navigator reads of a slow sensor: a detection only while the sensor is in odour
now (``OdourDetector.present``), so a MOX tail is no puff to surge on; a fast sensor's
navigator reads its detections unchanged."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from plume_pilot.detector import DetectorParams
from plume_pilot.mission import load_mission
from plume_pilot.mission.search import PlumeSearch
from plume_pilot.navigation import Phase
from plume_pilot.vehicle.base import LandedState, Mode, Telemetry
from sim.sitl.sensor import OdourResponse

FIELD = Path(__file__).resolve().parents[1] / "missions" / "field.yaml"
THR = 1.0
WIND = (0.0, 1.0)  # blowing to the east: upwind is west


class _NoPeakVehicle:
    """The search asks a compensating sensor's vehicle for nothing; a PID's for its peak."""

    def odour_peak_since(self, t_s: float) -> float | None:
        return None


def _search(sensor: DetectorParams) -> PlumeSearch:
    m = load_mission(FIELD)
    m = dataclasses.replace(m, sensor=dataclasses.replace(sensor, threshold=THR))
    vehicle = _NoPeakVehicle()
    return PlumeSearch(
        m,
        vehicle,  # type: ignore[arg-type]
        event=lambda _t: None,
        warn_once=lambda _k, _t: None,
        failsafes=[],
    )


def _tel(t_s: float, odour: float) -> Telemetry:
    return Telemetry(
        t_s=t_s,
        position_ned_m=(0.0, -0.5 * t_s, -2.0),
        velocity_ned_m_s=(0.0, -0.5, 0.0),
        armed=True,
        mode=Mode.OFFBOARD,
        mode_name="OFFBOARD",
        landed=LandedState.IN_AIR,
        battery_pct=100.0,
        wind_ned_m_s=WIND,
        wind_age_s=0.0,
        odour=odour,
        odour_age_s=0.0,
        heartbeat_age_s=0.0,
        link_ok=True,
    )


def _fly(sensor: DetectorParams, c_at, t_end_s: float, noise: float, seed: int = 0):
    """(t_s, detected, navigator in odour, navigator phase) per 10 Hz step of a search whose
    sensor (the SITL's response model, refreshed at 20 Hz) sees the concentration c_at(t)."""
    rise_s, decay_s = sensor.time_constants()
    state = {"t": 0.0}
    resp = OdourResponse(
        lambda: c_at(state["t"]), rise_s=rise_s, decay_s=decay_s, noise=noise, rng=np.random.default_rng(seed)
    )
    search, rows, t_prev = _search(sensor), [], 0.0
    for k in range(int(t_end_s * 20) + 1):
        state["t"] = t = k / 20.0
        resp.update(t)
        if k % 2 == 0 and k > 0:
            _vn, _ve, detected = search.step(_tel(t, resp.read(t)), t_prev, WIND)
            rows.append((t, detected, search.in_odour_now, search.nav_phase))
            t_prev = t
    return rows


def _puffs(t_s: float) -> float:
    # Three 0.5 s puffs of 200 thresholds, at 2, 4 and 6 s; then clean air.
    return 200.0 * THR if any(p <= t_s < p + 0.5 for p in (2.0, 4.0, 6.0)) else 0.0


def test_mox_navigator_leaves_the_puff_when_the_present_concentration_does():
    rows = _fly(DetectorParams(preset="mox"), _puffs, 40.0, THR / 30)
    # The raw decay keeps the detector detecting for tens of seconds after the last puff ...
    last_detection = max(t for t, det, *_ in rows if det)
    assert last_detection > 6.5 + 5.0 * np.log(30.0)
    # ... but the navigator is in a puff only during the puffs (and at most a window after) ...
    in_puff = [t for t, _, _, ph in rows if ph is Phase.IN_PUFF]
    assert in_puff and min(in_puff) >= 2.0 and max(in_puff) <= 6.5 + 1.0 + 1e-9
    assert all(ph is Phase.IN_PUFF for _, _, now, ph in rows if now)
    # ... so it surges and then casts while the raw tail still reads as a detection.
    casting = [t for t, det, _, ph in rows if ph is Phase.CAST and det]
    assert casting and min(casting) < 15.0


@pytest.mark.parametrize(
    "sensor",
    [
        DetectorParams(preset="pid"),
        DetectorParams(preset="pid", min_hits=2),
        DetectorParams(lag_s=0.3),
        DetectorParams(),
    ],
    ids=["pid", "pid-min-hits-2", "lag", "ideal"],
)
def test_fast_sensor_navigator_reads_the_detections_themselves(sensor):
    # Noisy readings around the threshold (every rise and fall the filter could act on).
    rng = np.random.default_rng(3)
    level = {round(k / 20.0, 2): v for k, v in enumerate(rng.uniform(0.0, 2.0 * THR, 20 * 30 + 1))}

    def c_at(t_s: float) -> float:
        return level[round(t_s, 2)]

    rows = _fly(sensor, c_at, 30.0, THR / 30, seed=4)
    assert any(det for _, det, *_ in rows) and not all(det for _, det, *_ in rows)
    assert [now for _, _, now, _ in rows] == [det for _, det, _, _ in rows]
