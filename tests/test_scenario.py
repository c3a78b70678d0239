"""Scenario schema, loading, overrides, error messages and the TOML round trip."""

from __future__ import annotations

import math
import tempfile
import warnings
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from neurotrack.scenario import (
    MAX_STEPS,
    CircleReference,
    ControllerConfig,
    DisturbanceConfig,
    Figure8Reference,
    InitialConfig,
    LineReference,
    RobotConfig,
    Scenario,
    ScenarioError,
    SharpTurnReference,
    SimConfig,
    SinusoidReference,
    StabilityWarning,
    WaypointsReference,
    load_scenario,
    parse_set,
    preset_description,
    preset_names,
    scenario_to_toml,
    validate_scenario,
)

PRESETS = preset_names()
REFERENCE_MODELS = [
    CircleReference,
    Figure8Reference,
    LineReference,
    SinusoidReference,
    SharpTurnReference,
    WaypointsReference,
]


def roundtrip(scenario: Scenario, directory: Path) -> Scenario:
    path = directory / "scenario.toml"
    path.write_text(scenario_to_toml(scenario), encoding="utf-8")
    return load_scenario(path)


def write(directory: Path, name: str, text: str) -> Path:
    path = directory / name
    path.write_text(text, encoding="utf-8")
    return path


# --- presets -----------------------------------------------------------------------------


def test_both_presets_are_shipped():
    assert {"report", "velocity_jump"} <= set(PRESETS)
    assert PRESETS == sorted(PRESETS)


@pytest.mark.parametrize("name", PRESETS)
def test_every_preset_validates_without_warnings(name):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        scenario = load_scenario(name)
    assert scenario.name == name
    description = preset_description(name)
    assert description and "\n" not in description
    assert scenario.description == description


@pytest.mark.parametrize("name", PRESETS)
def test_presets_use_the_report_robot_and_comparable_gains(name):
    s = load_scenario(name)
    assert (s.robot.mass, s.robot.inertia, s.robot.wheel_radius, s.robot.half_track) == (
        10.0, 0.5, 1.0, 1.0,
    )
    assert (s.controller.c4, s.controller.c5) == (5.0, 5.0)
    assert s.controller.b1 == s.controller.d1
    assert math.isclose(s.controller.b1 / s.controller.a1, s.controller.c1)


def test_report_preset_structure():
    s = load_scenario("report")
    assert isinstance(s.reference, CircleReference)
    assert s.reference.center == [0.0, 0.0] and s.reference.start_angle == 0.0
    assert s.controller.kind == "bioinspired"
    assert (s.sim.mode, s.sim.integrator) == ("dynamic", "rk4")


def test_velocity_jump_preset_starts_behind_a_line():
    s = load_scenario("velocity_jump")
    assert isinstance(s.reference, LineReference)
    x0, y0, _ = s.initial.pose
    # Behind the start of a line heading along +x, and off to the side.
    assert s.reference.heading == 0.0
    assert x0 < s.reference.start[0] and y0 != s.reference.start[1]


def test_unknown_preset_lists_the_presets():
    with pytest.raises(ScenarioError) as info:
        load_scenario("no_such_preset")
    assert "no_such_preset" in str(info.value)
    for name in PRESETS:
        assert name in str(info.value)
    with pytest.raises(ScenarioError):
        preset_description("no_such_preset")


# --- defaults ----------------------------------------------------------------------------


def test_defaults():
    s = Scenario()
    assert s.name == "custom" and s.description == ""
    assert s.robot == RobotConfig(
        mass=10.0, inertia=0.5, wheel_radius=1.0, half_track=1.0, torque_limit=None
    )
    assert s.reference == CircleReference(radius=2.0, speed=0.5, center=[0.0, 0.0])
    assert s.initial.pose == [0.0, 0.0, 0.0] and s.initial.twist == [0.0, 0.0]
    c = s.controller
    assert c.kind == "bioinspired" and c.b1 == c.d1
    assert s.estimator.kind == "oracle"
    assert s.disturbance == DisturbanceConfig(kind="none", force=0.0, moment=0.0)
    assert (s.sim.dt, s.sim.duration, s.sim.seed) == (0.01, 20.0, 0)
    assert (s.sim.mode, s.sim.integrator) == ("dynamic", "rk4")
    assert s.metrics.settling_tolerance == 0.05
    assert s.n_steps == 2000


def test_reference_defaults():
    assert Figure8Reference().period == 30.0
    assert LineReference().speed == 0.5
    assert SinusoidReference().wavelength == 6.0
    assert SharpTurnReference().turn_angle == math.pi / 2
    assert WaypointsReference().points[0] == [0.0, 0.0]
    assert len(WaypointsReference().points) == 5


def test_empty_file_gives_the_defaults_named_after_the_file(tmp_path):
    s = load_scenario(write(tmp_path, "my_case.toml", ""))
    assert s == Scenario(name="my_case")


def test_name_in_the_file_wins_over_the_stem(tmp_path):
    assert load_scenario(write(tmp_path, "a.toml", 'name = "b"\n')).name == "b"


def test_models_are_frozen():
    s = Scenario()
    with pytest.raises(ValueError):
        s.robot.mass = 3.0  # type: ignore[misc]


def test_strict_types_and_int_for_float():
    assert RobotConfig(mass=3).mass == 3.0
    with pytest.raises(ValueError):
        RobotConfig(mass="3")
    with pytest.raises(ValueError):
        SimConfig(seed=1.0)
    with pytest.raises(ValueError):
        SimConfig(seed=True)


# --- round trip --------------------------------------------------------------------------


@pytest.mark.parametrize("name", PRESETS)
def test_preset_round_trip(name, tmp_path):
    s = load_scenario(name)
    again = roundtrip(s, tmp_path)
    assert again == s
    assert scenario_to_toml(again) == scenario_to_toml(s)


@pytest.mark.parametrize("model", REFERENCE_MODELS)
def test_every_reference_kind_round_trips(model, tmp_path):
    s = Scenario(reference=model(), robot=RobotConfig(torque_limit=7.5))
    assert roundtrip(s, tmp_path) == s


def test_toml_writes_every_field_and_omits_none():
    text = scenario_to_toml(Scenario())
    for section in ("robot", "reference", "initial", "controller", "estimator", "disturbance",
                    "sim", "metrics"):
        assert f"[{section}]" in text
    assert "torque_limit" not in text
    assert "settling_tolerance = 0.05" in text
    assert "pose = [0.0, 0.0, 0.0]" in text


positive = st.floats(min_value=1e-9, max_value=1e9, allow_nan=False, allow_infinity=False)
finite = st.floats(allow_nan=False, allow_infinity=False)


@st.composite
def sim_configs(draw):
    dt = draw(st.floats(min_value=1e-4, max_value=1.0))
    steps = draw(st.integers(min_value=1, max_value=100_000))
    return SimConfig(
        dt=dt,
        duration=dt * steps,
        seed=draw(st.integers(min_value=0, max_value=2**63 - 1)),
        mode=draw(st.sampled_from(["dynamic", "kinematic"])),
        integrator=draw(st.sampled_from(["rk4", "euler"])),
    )


scenarios = st.builds(
    Scenario,
    name=st.text(alphabet="abcdefghijklmnopqrstuvwxyz0123456789_-", min_size=1, max_size=20),
    description=st.text(max_size=50),
    robot=st.builds(
        RobotConfig,
        mass=positive,
        inertia=positive,
        wheel_radius=positive,
        half_track=positive,
        torque_limit=st.none() | positive,
    ),
    controller=st.builds(
        ControllerConfig,
        kind=st.sampled_from(["bioinspired", "conventional"]),
        c1=positive, c2=positive, c3=positive, c4=positive, c5=positive,
        a1=positive, b1=positive, d1=positive,
    ),
    initial=st.builds(
        InitialConfig,
        pose=st.lists(finite, min_size=3, max_size=3),
        twist=st.lists(finite, min_size=2, max_size=2),
    ),
    sim=sim_configs(),
)


@pytest.mark.filterwarnings("ignore::neurotrack.scenario.StabilityWarning")
@given(scenarios)
def test_random_scenarios_round_trip(scenario):
    with tempfile.TemporaryDirectory() as directory:
        assert roundtrip(scenario, Path(directory)) == scenario


# --- overrides ---------------------------------------------------------------------------


def test_parse_set_reads_toml_values():
    parsed = parse_set([
        "initial.pose=[-1.0,-1.0,0.0]",
        "controller.kind=conventional",
        "sim.dt=0.001",
        "sim.seed=7",
        'name.quoted="3"',
        "robot.flag=true",
        "x.y=a=b",
    ])
    assert parsed["initial.pose"] == [-1.0, -1.0, 0.0]
    assert isinstance(parsed["initial.pose"], list)
    assert parsed["controller.kind"] == "conventional"
    assert parsed["sim.dt"] == 0.001 and type(parsed["sim.dt"]) is float
    assert parsed["sim.seed"] == 7 and type(parsed["sim.seed"]) is int
    assert parsed["name.quoted"] == "3"
    assert parsed["robot.flag"] is True
    assert parsed["x.y"] == "a=b"


def test_parse_set_later_item_wins():
    assert parse_set(["sim.dt=0.1", "sim.dt=0.2"]) == {"sim.dt": 0.2}


@pytest.mark.parametrize(
    "item", ["robot.mass", "mass=3", "=3", "robot..mass=3", ".mass=3", "robot.=3", ""]
)
def test_parse_set_rejects_malformed_items(item):
    with pytest.raises(ScenarioError) as info:
        parse_set([item])
    assert repr(item) in str(info.value)
    assert "KEY=VALUE" in str(info.value)


def test_overrides_apply_before_validation():
    s = load_scenario("report", parse_set([
        "initial.pose=[-1.0,-1.0,0.0]", "controller.kind=conventional", "sim.dt=0.001",
    ]))
    assert s.initial.pose == [-1.0, -1.0, 0.0]
    assert s.controller.kind == "conventional"
    assert s.sim.dt == 0.001
    assert s.name == "report"
    assert load_scenario("report").sim.dt == 0.01


def test_reference_kind_override_resets_the_reference_keys():
    assert isinstance(load_scenario("report").reference, CircleReference)
    assert load_scenario("report", {"reference.kind": "line"}).reference == LineReference()
    s = load_scenario("report", {"reference.kind": "line", "reference.speed": 1.0})
    assert s.reference == LineReference(speed=1.0)


def test_same_reference_kind_keeps_the_file_keys(tmp_path):
    path = write(tmp_path, "c.toml", '[reference]\nkind = "circle"\nradius = 3.0\n')
    s = load_scenario(path, {"reference.kind": "circle", "reference.speed": 1.0})
    assert s.reference == CircleReference(radius=3.0, speed=1.0)


def test_reference_key_on_the_default_reference(tmp_path):
    s = load_scenario(write(tmp_path, "d.toml", ""), {"reference.radius": 3.0})
    assert s.reference == CircleReference(radius=3.0)


def test_key_of_another_reference_kind_is_rejected():
    with pytest.raises(ScenarioError) as info:
        load_scenario("report", {"reference.heading": 1.0})
    message = str(info.value)
    assert "reference.heading" in message and "radius" in message and "circle" in message


def test_override_deeper_than_the_schema_is_rejected():
    with pytest.raises(ScenarioError, match="robot.mass"):
        load_scenario("report", {"robot.mass.kg": 1.0})
    with pytest.raises(ScenarioError, match="initial.pose"):
        load_scenario("report", {"initial.pose.x": 1.0})


def test_override_inside_a_non_table_is_rejected(tmp_path):
    path = write(tmp_path, "s.toml", "robot = 5\n")
    with pytest.raises(ScenarioError, match="not a table"):
        load_scenario(path, {"robot.mass": 1.0})


# --- stability warning -------------------------------------------------------------------


def test_unequal_bounds_warn():
    with pytest.warns(StabilityWarning, match="b1"):
        ControllerConfig(b1=3.0, d1=4.0)
    with pytest.warns(StabilityWarning, match="61-65"):
        load_scenario("report", {"controller.b1": 3.0})


@pytest.mark.parametrize(
    "controller",
    [{}, {"b1": 3.0, "d1": 3.0}, {"kind": "conventional", "b1": 3.0, "d1": 4.0}],
)
def test_no_warning_otherwise(controller):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ControllerConfig(**controller)


# --- validation messages -----------------------------------------------------------------


def test_every_problem_is_listed_on_its_own_line():
    data = {"robot": {"mass": -1.0, "inertia": 0, "mas": 2.0}, "sim": {"dt": "fast"}}
    with pytest.raises(ScenarioError) as info:
        validate_scenario(data, "case.toml")
    message = str(info.value)
    lines = message.splitlines()
    assert lines[0].startswith("case.toml")
    assert "  robot.mass: must be > 0 (got -1.0)" in lines
    assert "  robot.inertia: must be > 0 (got 0)" in lines
    assert any(line.startswith("  robot.mas: unknown key") and "wheel_radius" in line
               for line in lines)
    assert '  sim.dt: expected a number (got "fast")' in lines
    assert len(lines) == 5
    assert "pydantic" not in message and "http" not in message


@pytest.mark.parametrize(
    "overrides, expected",
    [
        ({"reference.kind": "waypoints", "reference.points": [[0.0, 0.0], [0.0, 0.0]]},
         "reference.points"),
        ({"reference.kind": "waypoints", "reference.points": [[0.0, 0.0]]}, "at least 2"),
        ({"reference.kind": "sharp_turn", "reference.turn_angle": 4.0}, "turn_angle"),
        ({"reference.kind": "sharp_turn", "reference.turn_angle": 0.0}, "turn_angle"),
        ({"disturbance.kind": "sinusoid"}, "frequency"),
        ({"sim.duration": 0.001}, ">= dt"),
        ({"sim.duration": MAX_STEPS * 0.01 * 1.5}, "5,000,000"),
        ({"sim.seed": -1}, "sim.seed"),
        ({"robot.torque_limit": 0.0}, "robot.torque_limit"),
        ({"reference.speed": -1.0}, "reference.speed"),
        ({"name": "../up"}, "name"),
        ({"estimator.kind": "ukf"}, "oracle"),
    ],
)
def test_invalid_values_are_rejected(overrides, expected):
    with pytest.raises(ScenarioError, match=expected):
        load_scenario("report", overrides)


def test_zero_line_speed_is_a_set_point():
    s = load_scenario("report", {"reference.kind": "line", "reference.speed": 0})
    assert s.reference.speed == 0.0


def test_missing_reference_kind_lists_the_kinds(tmp_path):
    with pytest.raises(ScenarioError) as info:
        load_scenario(write(tmp_path, "s.toml", "[reference]\nradius = 3.0\n"))
    assert "reference.kind" in str(info.value) and "figure8" in str(info.value)


# --- files -------------------------------------------------------------------------------


def test_missing_file(tmp_path):
    with pytest.raises(ScenarioError, match="not found"):
        load_scenario(tmp_path / "nope.toml")


def test_invalid_toml_gives_line_and_column(tmp_path):
    path = write(tmp_path, "bad.toml", "name = 'x'\n[robot\nmass = 1\n")
    with pytest.raises(ScenarioError) as info:
        load_scenario(str(path))
    assert str(path) in str(info.value) and "line 2" in str(info.value)


def test_directory_is_not_a_scenario(tmp_path):
    (tmp_path / "dir.toml").mkdir()
    with pytest.raises(ScenarioError, match="directory"):
        load_scenario(tmp_path / "dir.toml")


def test_file_in_cwd_named_like_a_preset_is_a_path(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    write(tmp_path, "report", 'name = "mine"\n')
    assert load_scenario("report").name == "mine"


def test_directory_in_cwd_named_like_a_preset_does_not_shadow_it(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "report").mkdir()
    assert load_scenario("report").name == "report"
