"""Mission files: every shipped one loads; bad ones are refused before connecting, naming
the file, the key and the reason, with exit code 2."""

from __future__ import annotations

import socket
from pathlib import Path

import pytest

from plume_common.dataconf import ConfigError
from plume_pilot.cli import main
from plume_pilot.mission import Action, load_mission

MISSIONS = Path(__file__).resolve().parent.parent / "missions"


@pytest.mark.parametrize("path", sorted(MISSIONS.glob("*.yaml")), ids=lambda p: p.name)
def test_shipped_missions_load(path):
    m = load_mission(path)
    assert m.search_altitude_m > 0 and isinstance(m.end_action, Action)


BAD = [
    ("unknown key", "strategy:\n  ground_sped_m_s: 1.0\n", "strategy.ground_sped_m_s", "unknown key"),
    ("wrong type", "max_mission_time_s: soon\n", "max_mission_time_s", "must be a number"),
    ("impossible value", "arrival:\n  confirm_m: -1\n", "arrival.confirm_m", "must be > 0"),
    ("bad enum", "end_action: crash\n", "end_action", "must be one of"),
    (
        "alpha order",
        "strategy:\n  navigator: {alpha_min_deg: 90, alpha_max_deg: 30}\n",
        "strategy.navigator.alpha_min_deg/alpha_max_deg",
        "alpha_min <= alpha_max",
    ),
    ("above fence", "search_altitude_m: 50\n", "search_altitude_m", "geofence.max_altitude_m"),
    (
        "negative speed",
        "strategy:\n  navigator: {ground_speed_m_s: -1}\n",
        "strategy.navigator.ground_speed_m_s",
        "> 0",
    ),
    ("old strategy key", "strategy:\n  odour_threshold: 0.1\n", "strategy.odour_threshold", "unknown key"),
    ("bad threshold", "sensor:\n  threshold: 0\n", "sensor.threshold", "> 0"),
    ("negative wind settle", "failsafes:\n  wind_settle_s: -5\n", "failsafes.wind_settle_s", ">= 0"),
    (
        "infotaxis cell not dividing the grid",
        "strategy:\n  navigator: {strategy: infotaxis, infotaxis: {cell_m: 0.7}}\n",
        "strategy.navigator.infotaxis.grid_upwind_m",
        "must divide the grid",
    ),
    (
        "infotaxis likelihood not positive",
        "strategy:\n  navigator: {strategy: infotaxis, infotaxis: {model: {diffusivity_m2_s: 0}}}\n",
        "strategy.navigator.infotaxis.model.diffusivity_m2_s",
        "> 0",
    ),
    (
        "infotaxis grid not positive",
        "strategy:\n  navigator: {strategy: infotaxis, infotaxis: {grid_half_width_m: -5}}\n",
        "strategy.navigator.infotaxis.grid_half_width_m",
        "> 0",
    ),
    (
        "entropy arrival without a belief",
        "arrival:\n  max_entropy_bits: 2.0\n",
        "arrival.max_entropy_bits",
        "only with strategy.navigator.strategy infotaxis",
    ),
    (
        "decay window not positive",
        "sensor:\n  preset: mox\n  decay_window_s: 0\n",
        "sensor.decay_window_s",
        "> 0",
    ),
    (
        "entropy limit not positive",
        "strategy:\n  navigator: {strategy: infotaxis}\narrival:\n  max_entropy_bits: 0\n",
        "arrival.max_entropy_bits",
        "> 0",
    ),
]


@pytest.mark.parametrize("name,text,key,reason", BAD, ids=[b[0] for b in BAD])
def test_bad_mission_refused_before_connecting(tmp_path, capsys, name, text, key, reason):
    f = tmp_path / "bad.yaml"
    f.write_text(text)
    with pytest.raises(ConfigError) as e:
        load_mission(f)
    assert e.value.key == key and reason in e.value.reason
    # Hold the port ourselves: had fly tried to connect, binding would fail (exit 3).
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    try:
        port = s.getsockname()[1]
        rc = main(
            [
                "fly",
                "--mission",
                str(f),
                "--connect",
                f"udpin:127.0.0.1:{port}",
                "--log",
                str(tmp_path / "logs"),
                "--timeout",
                "1",
            ]
        )
    finally:
        s.close()
    err = capsys.readouterr().err
    assert rc == 2
    assert str(f) in err and key in err and reason in err
    assert "Traceback" not in err
    assert not (tmp_path / "logs").exists()


def test_missing_file_and_bad_url(tmp_path, capsys):
    assert main(["fly", "--mission", str(tmp_path / "nope.yaml")]) == 2
    assert "nope.yaml" in capsys.readouterr().err
    assert main(["fly", "--connect", "carrier-pigeon://coop:1"]) == 2
    assert "carrier-pigeon" in capsys.readouterr().err


def test_connect_timeout_exit_3(tmp_path, capsys):
    # Nobody sends to this port: no heartbeat within the timeout -> link failure.
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    rc = main(
        ["fly", "--connect", f"udpin:127.0.0.1:{port}", "--log", str(tmp_path / "l"), "--timeout", "0.5"]
    )
    assert rc == 3
    assert "no autopilot heartbeat" in capsys.readouterr().err


def test_bad_port_and_unusable_log_dir_are_bad_input(tmp_path, capsys):
    # A connection string that cannot be a socket address is a usage error (2), not a link
    # failure (3); so is a --log path that cannot be a directory. Neither a traceback.
    assert main(["fly", "--connect", "udpin:0.0.0.0:14540x"]) == 2
    err = capsys.readouterr().err
    assert "14540x" in err and "Traceback" not in err
    assert main(["fly", "--connect", "udp://:99999"]) == 2
    assert "99999" in capsys.readouterr().err
    f = tmp_path / "a-file"
    f.write_text("")
    assert main(["fly", "--log", str(f / "logs"), "--timeout", "0.1"]) == 2
    err = capsys.readouterr().err
    assert str(f / "logs") in err and "Traceback" not in err


def test_threshold_left_to_the_world_is_refused_until_filled():
    from plume_pilot.mission import MissionRunner, check_flyable
    from plume_pilot.threshold import mission_in_world, world_threshold
    from plume_pilot.vehicle.fake import FakeVehicle
    from sim.config import WorldConfig
    from sim.plume import PlumeParams

    demo = load_mission(MISSIONS / "demo.yaml")
    assert demo.sensor.threshold is None
    for refuse in (
        lambda: check_flyable(demo),
        lambda: MissionRunner(demo, FakeVehicle(lambda t, p: 0.0, lambda t, p: (1.0, 0.0))),
    ):
        with pytest.raises(ConfigError) as e:
            refuse()
        assert e.value.key == "sensor.threshold" and "sensor.threshold" in str(e.value)
    world = WorldConfig(plume=PlumeParams(emission_rate_per_s=2.0))  # C* twice the example's
    filled = mission_in_world(demo, world)
    assert filled.sensor.threshold == world_threshold(world) > 0 and filled.strategy == demo.strategy
    check_flyable(filled)
    # A mission that states its sensor's threshold keeps it.
    example = load_mission(MISSIONS / "example.yaml")
    assert world_threshold(world) != example.sensor.threshold  # else keeping it shows nothing
    assert mission_in_world(example, world).sensor.threshold == example.sensor.threshold == 0.0635


def test_strategy_embeds_the_navigators_parameters():
    from plume_pilot.navigation import NavigatorParams

    f = MISSIONS / "demo.yaml"
    m = load_mission(f)
    assert m.strategy.navigator.ground_speed_m_s == 0.5  # the demo states it; the default is the navigator's
    from plume_pilot.mission import Mission

    assert Mission().strategy.navigator == NavigatorParams()


def test_example_mission_states_every_key():
    """missions/example.yaml is the mission reference: every parameter appears in it."""
    import dataclasses
    import typing

    import yaml

    from plume_pilot.mission import Mission

    missing = []

    def walk(cls: type, d: object, path: str) -> None:
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            key = f"{path}{f.name}"
            if not isinstance(d, dict) or f.name not in d:
                missing.append(key)
            elif dataclasses.is_dataclass(hints[f.name]):
                walk(hints[f.name], d[f.name], key + ".")

    walk(Mission, yaml.safe_load((MISSIONS / "example.yaml").read_text()), "")
    assert missing == []
