"""What the arrival rule reads of a slow sensor: the concentration the sensor is in now
(``OdourDetector.present``: a MOX sensor's decay inverted), so a tail of readings metres
past a puff is no odour there; a fast sensor's readings unchanged."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plume_common.dataconf import ConfigError
from plume_pilot.detector import DetectorParams, OdourDetector
from plume_pilot.mission import mission_from_dict
from plume_pilot.mission.replay import TrackRow, feed, replay, replay_steps
from plume_pilot.mission.schema import Arrival
from sim.sitl.sensor import OdourResponse

THR = 1.0
RATE_HZ = 10.0  # the field mission's step rate: one reading per step


def _puff_train(c_at, t_end_s: float, rise_s: float, decay_s: float, noise: float, seed: int = 0):
    """(t_s, reading) of a sensor with the given response to the concentration ``c_at(t)``
    (refreshed at 20 Hz, the SITL's plume step), read at RATE_HZ."""
    state = {"t": 0.0}
    resp = OdourResponse(
        lambda: c_at(state["t"]), rise_s=rise_s, decay_s=decay_s, noise=noise, rng=np.random.default_rng(seed)
    )
    out, t = [], 0.0
    for k in range(int(t_end_s * 20) + 1):
        t = k / 20.0
        state["t"] = t
        resp.update(t)
        if k % int(20 / RATE_HZ) == 0:
            out.append((t, resp.read(t)))
    return out


def _run(params: DetectorParams, readings):
    det = OdourDetector(params.with_threshold(THR))
    rows = []
    for t, y in readings:
        hit = bool(det.update(np.array([y]), t_s=t)[0])
        rows.append((t, y, hit, bool(det.in_odour()[0]), float(det.present[0]), float(det.compensated[0])))
    return rows


def _puffs(t_s: float) -> float:
    # Three 0.5 s puffs of 200 thresholds, at 2, 4 and 6 s; then clean air.
    return 200.0 * THR if any(p <= t_s < p + 0.5 for p in (2.0, 4.0, 6.0)) else 0.0


def test_mox_tail_is_detected_but_not_in_odour():
    readings = _puff_train(_puffs, 60.0, 1.0, 5.0, THR / 30)
    rows = _run(DetectorParams(preset="mox"), readings)
    # The detector's raw decay keeps a detection for tens of seconds after the last puff ...
    last_hit = max(t for t, _, hit, *_ in rows if hit)
    assert last_hit > 6.5 + 5.0 * math.log(30.0)  # 5 s * ln(peak / threshold), peak > 30
    # ... while the sensor is in odour only during the puffs and at most a window after.
    fresh = [t for t, _, _, fr, *_ in rows if fr]
    assert fresh and min(fresh) >= 2.0 and max(fresh) <= 6.5 + 1.0 + 1e-9
    # Every puff is met, among the readings of its own rise.
    for p in (2.0, 4.0, 6.0):
        assert any(p <= t <= p + 0.6 for t in fresh)


def test_mox_present_concentration_reaches_the_level_a_pid_reads():
    # One 0.2 s puff of 200 thresholds: the raw MOX reading stays below a level of 40
    # (200 (1 - exp(-0.2 / 1 s)) = 36), what the arrival reads (the rise inverted) meets it,
    # as the PID's does.
    def puff(t):
        return 200.0 * THR if 2.0 <= t < 2.2 else 0.0

    mox = _run(DetectorParams(preset="mox"), _puff_train(puff, 10.0, 1.0, 5.0, THR / 30))
    pid = _run(DetectorParams(preset="pid"), _puff_train(puff, 10.0, 0.1, 0.1, THR / 30))
    assert max(r[1] for r in mox) < 40.0 * THR
    assert max(r[4] for r in mox if r[3]) >= 40.0 * THR
    assert max(r[4] for r in pid if r[3]) >= 40.0 * THR


def test_mox_clean_air_and_a_faint_tail_are_never_in_odour():
    # Clean air with the preset's noise, then a tail decaying from 2 thresholds: no reading
    # is "in odour" (the noise inverted as a rise would be).
    readings = _puff_train(lambda t: 0.0, 300.0, 1.0, 5.0, THR / 30, seed=3)
    assert not any(r[3] for r in _run(DetectorParams(preset="mox"), readings))
    noise = np.random.default_rng(4).normal(0.0, THR / 30, len(readings))
    tail = [(t, 2.0 * THR * math.exp(-t / 5.0) + n) for (t, _), n in zip(readings, noise, strict=True)]
    rows = _run(DetectorParams(preset="mox"), tail)
    assert not any(fr for t, _, _, fr, *_ in rows if t >= 1.0)


FAST = [DetectorParams(preset="pid"), DetectorParams(), DetectorParams(lag_s=0.3)]


@pytest.mark.parametrize("params", FAST)
def test_fast_or_unlagged_sensor_present_is_the_compensated_reading(params):
    rows = _run(params, _puff_train(_puffs, 20.0, 0.1, 0.1, THR / 30))
    for _, _, hit, fresh, present, comp in rows:
        assert present == comp or (math.isnan(present) and math.isnan(comp))
        assert fresh == hit
    assert not params.inverts_decay


def test_inverts_decay_only_for_a_sensor_slower_than_two_windows():
    assert DetectorParams(preset="mox").inverts_decay
    assert not DetectorParams(preset="pid").inverts_decay
    assert not DetectorParams(rise_s=0.5, decay_s=1.9).inverts_decay
    assert DetectorParams(rise_s=0.5, decay_s=1.9, decay_window_s=0.5).inverts_decay


@pytest.mark.parametrize("bad", [0.0, -1.0, "x"])
def test_bad_decay_window_is_refused_naming_the_key(bad):
    with pytest.raises(ConfigError) as e:
        mission_from_dict({"sensor": {"preset": "mox", "decay_window_s": bad}})
    assert "sensor.decay_window_s" in str(e.value)


def test_mission_takes_decay_window():
    m = mission_from_dict({"sensor": {"preset": "mox", "decay_window_s": 2.0}})
    assert m.sensor.decay_window_s == 2.0


# ------------------------------------------------------------------ the replay


def _track(readings, east_of):
    """A replayable track: flying upwind (-east) at 0.5 m/s, readings as given; ``detected``
    as the detector flew it."""
    det = OdourDetector(DetectorParams(preset="mox").with_threshold(THR))
    rows = []
    for t, y in readings:
        hit = bool(det.update(np.array([y]), t_s=t)[0])
        c = float(det.compensated[0])
        rows.append(TrackRow(t, (0.0, east_of(t)), c, hit, (0.0, 1.0), (0.0, -0.5), y))
    return rows


def test_replay_with_the_sensor_drops_the_tail_it_flew_on():
    # A puff at 2-2.5 s while flying upwind at 0.5 m/s, then on upwind on its tail: fed every
    # logged detection the rule is leashed only once the tail has faded below the threshold
    # (about 22 s later, 11 m on); fed the sensor's present concentration, 2 m upwind of
    # where the puff was met.
    readings = _puff_train(lambda t: 200.0 if 2.0 <= t < 2.5 else 0.0, 40.0, 1.0, 5.0, THR / 30)
    rows = _track(readings, lambda t: 30.0 - 0.5 * t)
    cfg = Arrival(odour_level=5.0, max_upwind_of_last_detection_m=2.0, lost_s=60.0)
    sensor = DetectorParams(preset="mox").with_threshold(THR)
    heard = [r.ne_m[1] for r, _, h in feed(rows, sensor) if h]
    assert heard and min(heard) >= 30.0 - 0.5 * 3.6
    assert min(r.ne_m[1] for r, _, h in feed(rows) if h) < 30.0 - 0.5 * 20.0

    def leashed_at(s):
        for r, rule in replay_steps(rows, cfg, s):
            if rule.leashed:
                return r.ne_m[1]
        return None

    assert leashed_at(sensor) >= min(heard) - 2.0 - 0.1
    assert leashed_at(None) < leashed_at(sensor) - 8.0
    # Neither declares on one episode; the replay runs the sensor's path.
    assert replay(rows, cfg) is None and replay(rows, cfg, sensor) is None
