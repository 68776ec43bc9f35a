"""Strict configuration loading: unknown keys and bad values name file, key and reason."""

import pytest

from plume_common.dataconf import ConfigError, from_dict, load
from sim.config import WorldConfig


def test_defaults_load_from_empty():
    assert from_dict(WorldConfig, {}) == WorldConfig()


def test_nested_values(tmp_path):
    p = tmp_path / "w.yaml"
    p.write_text("wind:\n  turbulence_intensity: 0.3\nplume:\n  release_period_s: 2\ndt_s: 0.1\n")
    w = load(WorldConfig, p)
    assert w.wind.turbulence_intensity == 0.3 and w.plume.release_period_s == 2.0 and w.dt_s == 0.1


@pytest.mark.parametrize(
    "text, key, reason",
    [
        ("wind:\n  turbulence_intensty: 0.3\n", "wind.turbulence_intensty", "unknown key"),
        ("wind:\n  turbulence_intensity: -0.1\n", "wind.turbulence_intensity", ">= 0"),
        ("plume:\n  growth_exponent_h: 0\n", "plume.growth_exponent_h", "> 0"),
        ("wind:\n  turbulence_intensity: high\n", "wind.turbulence_intensity", "number"),
        ("dt_s: 5\n", "dt_s", "advection_step_s"),
        ("speed: 3\n", "speed", "unknown key"),
    ],
)
def test_bad_config_names_file_key_reason(tmp_path, text, key, reason):
    p = tmp_path / "bad.yaml"
    p.write_text(text)
    with pytest.raises(ConfigError) as e:
        load(WorldConfig, p)
    msg = str(e.value)
    assert str(p) in msg and key in msg and reason in msg
    assert e.value.key == key


def test_unreadable_and_invalid_yaml(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        load(WorldConfig, tmp_path / "missing.yaml")
    p = tmp_path / "x.yaml"
    p.write_text("wind: [1, 2\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load(WorldConfig, p)
    p.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="mapping"):
        load(WorldConfig, p)


# ---- input files that used to slip through


def test_empty_file_is_refused(tmp_path):
    from plume_pilot.experiment import ExperimentSpec
    from plume_pilot.mission import load_mission

    p = tmp_path / "empty.yaml"
    for text in ("", "\n", "# only a comment\n"):
        p.write_text(text)
        # An empty experiment file used to run a 1,000-flight default; an empty mission file
        # the built-in defaults.
        for load_it in (lambda: load(ExperimentSpec, p), lambda: load_mission(p)):
            with pytest.raises(ConfigError, match="empty") as e:
                load_it()
            assert str(p) in str(e.value)


def test_duplicate_key_is_refused_naming_key_and_line(tmp_path):
    p = tmp_path / "dup.yaml"
    p.write_text("wind:\n  turbulence_intensity: 0.3\n  mean_speed_m_s: 1.0\n  turbulence_intensity: 0.1\n")
    with pytest.raises(ConfigError) as e:
        load(WorldConfig, p)
    msg = str(e.value)
    assert str(p) in msg and "turbulence_intensity" in msg and "duplicate" in msg and "line 4" in msg
    assert "line 2" in msg  # where it was first given
    p.write_text("dt_s: 0.1\ndt_s: 0.2\n")
    with pytest.raises(ConfigError, match="duplicate"):
        load(WorldConfig, p)
    # A YAML merge key is not a duplicate: the explicit value overrides the merged one.
    from plume_common.dataconf import load_yaml

    p.write_text("a: &b {x: 1, y: 2}\nc:\n  <<: *b\n  x: 3\n")
    assert load_yaml(p)["c"] == {"x": 3, "y": 2}


@pytest.mark.parametrize(
    "text,value", [("dt_s: 5e-2\n", 0.05), ("dt_s: 1E-1\n", 0.1), ("dt_s: +2.5e-2\n", 0.025)]
)
def test_exponent_without_a_dot_is_a_number(tmp_path, text, value):
    # YAML 1.1 (PyYAML) reads 3e2 as a string; YAML 1.2 and every person read a number.
    p = tmp_path / "w.yaml"
    p.write_text(text)
    assert load(WorldConfig, p).dt_s == pytest.approx(value)


def test_exponent_number_in_a_mission_and_strings_still_refused(tmp_path):
    from plume_pilot.mission import load_mission

    p = tmp_path / "m.yaml"
    p.write_text("max_mission_time_s: 3e2\n")
    assert load_mission(p).max_mission_time_s == 300.0
    for bad in ("max_mission_time_s: '3e2'\n", "max_mission_time_s: 3e2s\n", "max_mission_time_s: e2\n"):
        p.write_text(bad)
        with pytest.raises(ConfigError, match="must be a number"):
            load_mission(p)


def test_undecodable_file_names_the_file(tmp_path):
    p = tmp_path / "latin1.yaml"
    p.write_bytes("name: caf\xe9\n".encode("latin-1"))
    with pytest.raises(ConfigError) as e:
        load(WorldConfig, p)
    assert str(p) in str(e.value) and "UTF-8" in str(e.value)


def test_missing_required_key_is_named(tmp_path):
    from plume_pilot.mission import load_mission

    p = tmp_path / "m.yaml"
    p.write_text("transit: {north_m: 5.0}\n")
    with pytest.raises(ConfigError) as e:
        load_mission(p)
    assert e.value.key == "transit.east_m" and "missing" in e.value.reason
    assert str(p) in str(e.value) and "__init__" not in str(e.value)
