"""The arrival rule's dwell (arrival.dwell_s) and its replay on logged tracks
(plume_pilot.mission.replay)."""

from __future__ import annotations

import pytest

from plume_pilot.mission import mission_from_dict
from plume_pilot.mission.replay import TrackRow, read_track, replay
from plume_pilot.mission.schema import Arrival
from plume_pilot.mission.source import ArrivalPhase, ArrivalRule

WIND = (0.0, 1.0)  # downwind is east: upwind is -east


def _cfg(**kw) -> Arrival:
    base = dict(odour_level=5.0, max_upwind_of_last_detection_m=2.0, lost_s=5.0, near_level=50.0)
    return Arrival(**(base | kw))


def _circle(rule: ArrivalRule, t_end_s: float, reading: float = 100.0, creep_m_per_s: float = 0.0):
    """Around the source: a strong detection every 2 s at the edge (creeping upwind at
    ``creep_m_per_s``), the vehicle 1.5 m upwind of it in between (never leashed), so the
    only exits are lost ones (none here: odour keeps coming). The time it declared (None)."""
    t = 0.0
    rule.step(t, (0.0, 10.0), (0.0, 0.0), WIND)
    while t < t_end_s:
        t += 1.0
        edge_e = 10.0 - creep_m_per_s * t
        rule.on_detection(t, (0.0, edge_e), reading)
        rule.step(t, (0.0, edge_e), (0.0, 0.0), WIND)
        if rule.declared_phase:
            return t
        t += 1.0
        rule.step(t, (0.0, edge_e - 1.5), (0.0, 0.0), WIND)
        if rule.declared_phase:
            return t
    return None


def test_without_dwell_circling_among_strong_readings_never_declares():
    r = ArrivalRule(_cfg())
    assert _circle(r, 200.0) is None and r.confirmations == 0


def test_dwell_declares_once_the_edge_has_stayed_for_dwell_s():
    r = ArrivalRule(_cfg(dwell_s=30.0, edge_offset_m=0.5))
    t = _circle(r, 200.0)
    # The dwell starts at the first detection (t 1 s, engaged): declared at the first step
    # 30 s later.
    assert t == 31.0 and r.phase is ArrivalPhase.GOTO
    assert r.declared.east_m == pytest.approx(10.0 - 0.5)
    assert "moved no more than 1 m upwind in 30s" in r.reason()


def test_an_edge_creeping_upwind_by_more_than_dwell_m_restarts_the_dwell():
    # 0.05 m/s: 1.5 m in 30 s, more than dwell_m 1: never declared in 100 s ...
    assert _circle(ArrivalRule(_cfg(dwell_s=30.0, dwell_m=1.0)), 100.0, creep_m_per_s=0.05) is None
    # ... but with dwell_m 2 it is.
    assert _circle(ArrivalRule(_cfg(dwell_s=30.0, dwell_m=2.0)), 100.0, creep_m_per_s=0.05) is not None


def test_dwell_needs_readings_at_its_level_to_keep_coming():
    # dwell_level above the readings: no declaration (the near-source rules are engaged).
    assert _circle(ArrivalRule(_cfg(dwell_s=30.0, dwell_level=500.0)), 200.0) is None
    assert _circle(ArrivalRule(_cfg(dwell_s=30.0, dwell_level=500.0)), 200.0, reading=600.0) == 31.0
    # Without dwell_level: confirm_level's, then odour_level's.
    assert _circle(ArrivalRule(_cfg(dwell_s=30.0, confirm_level=200.0)), 100.0) is None
    # Strong readings stop: the newest is older than lost_s, no declaration.
    r = ArrivalRule(_cfg(dwell_s=30.0))
    r.step(0.0, (0.0, 10.0), (0.0, 0.0), WIND)
    r.on_detection(1.0, (0.0, 10.0), 100.0)
    for t in range(2, 20):
        r.on_detection(float(t), (0.0, 10.0), 6.0)  # weak detections only
    r.step(40.0, (0.0, 10.0), (0.0, 0.0), WIND)
    assert not r.declared_phase


def test_dwell_waits_for_the_near_source_rules():
    # Weak readings (below near_level): not engaged, no dwell however long.
    r = ArrivalRule(_cfg(dwell_s=30.0, dwell_level=5.0))
    assert _circle(r, 100.0, reading=20.0) is None and not r.engaged(100.0)


def test_dwell_keys_are_validated_with_their_names():
    for key, bad in (("dwell_s", -1), ("dwell_m", 0), ("dwell_level", "strong")):
        with pytest.raises(Exception, match=f"arrival.{key}"):
            mission_from_dict({"arrival": {key: bad}}, "m.yaml")


# ------------------------------------------------------------------ the replay
def _rows() -> list[TrackRow]:
    """A track like _circle's, as logged rows."""
    rows, t = [], 0.0
    rows.append(TrackRow(t, (0.0, 10.0), 0.0, False, WIND, (0.0, 0.0)))
    while t < 100.0:
        t += 1.0
        rows.append(TrackRow(t, (0.0, 10.0), 100.0, True, WIND, (0.0, 0.0)))
        t += 1.0
        rows.append(TrackRow(t, (0.0, 8.5), 0.0, False, WIND, (0.0, 0.0)))
    return rows


def test_replay_finds_the_variants_first_declaration():
    assert replay(_rows(), _cfg()) is None
    d = replay(_rows(), _cfg(dwell_s=30.0, edge_offset_m=0.5))
    assert d.t_s == 31.0 and d.east_m == pytest.approx(9.5) and "30s" in d.reason


def test_read_track_keeps_the_search_steps(tmp_path):
    p = tmp_path / "trajectory.csv"
    head = "t_s,phase,north_m,east_m,odour_peak,detected,wind_n_m_s,wind_e_m_s,cmd_n_m_s,cmd_e_m_s\n"
    p.write_text(
        head + "1.0,TAKEOFF,0,0,nan,False,nan,nan,0,0\n"
        "2.0,SWEEP,1,2,nan,False,0,1,0.5,0\n"
        "3.0,SEARCH,1,3,80.5,True,nan,nan,0,-0.5\n"
        "4.0,ENDING,1,3,nan,False,0,1,0,0\n"
    )
    rows = list(read_track(p))
    assert [r.t_s for r in rows] == [2.0, 3.0]
    assert rows[0].wind_ne_m_s == (0.0, 1.0) and rows[1].wind_ne_m_s is None
    assert rows[1].detected and rows[1].reading == 80.5 and rows[1].ne_m == (1.0, 3.0)
