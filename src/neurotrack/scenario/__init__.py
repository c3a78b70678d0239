"""Scenario files: schema, validation, presets.

A scenario is everything one run needs: the robot, the reference to follow, the initial
state, the controller and estimator, the sensors, the noise, a disturbance, the loop
settings and the metric settings. It is written as a TOML file with one table per section::

    name = "report"

    [robot]
    mass = 10.0

    [reference]
    kind = "circle"
    radius = 2.0

Every section and every key may be left out; it then takes the default documented on
its model (docs/scenarios.md lists them all). Presets are scenario files shipped in
``neurotrack/presets``. :func:`load_scenario` turns every problem into one
:class:`ScenarioError` with a message meant for the person who wrote the file.

The package, one job per module (each imports only those above it):

- ``errors``: :class:`ScenarioError`, :class:`StabilityWarning`, :class:`PlantWarning`.
- ``fields``: reading the schema's annotations (the models a field holds, item types).
- ``schema``: the pydantic models, :class:`Scenario` and its sections, and their checks.
- ``toml``: reading a ``KEY=VALUE`` value (:func:`parse_value`), writing TOML values and
  whole scenarios (:func:`toml_value`, :func:`value_text`, :func:`scenario_to_toml`).
- ``validation``: :func:`validate_scenario`, pydantic's errors worded as one message.
- ``presets``: :func:`preset_names`, :func:`preset_text`, :func:`preset_description`.
- ``overrides``: dotted-key overrides (:func:`parse_set`, :func:`with_overrides`).
- ``load``: :func:`load_scenario` (a preset or a file, with overrides), :func:`validate_file`.
- ``reference_doc``: the generated docs/scenarios.md (:func:`scenario_reference_markdown`).
"""

from neurotrack.scenario.errors import PlantWarning, ScenarioError, StabilityWarning
from neurotrack.scenario.load import load_scenario, validate_file
from neurotrack.scenario.overrides import parse_set, split_assignment, with_overrides
from neurotrack.scenario.presets import preset_description, preset_names, preset_text
from neurotrack.scenario.reference_doc import REFERENCE_DOC_INTRO, scenario_reference_markdown
from neurotrack.scenario.schema import (
    ALPHA_MIN,
    COVARIANCE_MAX,
    DT_MAX,
    DT_MIN,
    DURATION_MAX,
    MAGNITUDE_MAX,
    MAX_STEPS,
    MUJOCO_BODY_MIN,
    NAME_MAX_BYTES,
    NONE_WORD,
    POSITIVE_MIN,
    SEED_LIMIT,
    SPREAD_MIN,
    TEXT_MAX,
    VARIANCE_MIN,
    CircleReference,
    ControllerConfig,
    ControllerKind,
    DisturbanceConfig,
    DisturbanceKind,
    EstimatorConfig,
    EstimatorKind,
    Figure8Reference,
    InitialConfig,
    IntegratorKind,
    LineReference,
    Matrix2,
    Matrix2PD,
    Matrix3,
    Matrix3PD,
    MetricsConfig,
    NoiseConfig,
    PlantConfig,
    PlantKind,
    Pose,
    Rate,
    ReferenceConfig,
    RobotConfig,
    Scenario,
    SensorsConfig,
    SharpTurnReference,
    SimConfig,
    SimMode,
    SinusoidReference,
    StdPose,
    StdTwist,
    TwistSource,
    Vec2,
    VelocityFilterKind,
    WaypointsReference,
)
from neurotrack.scenario.toml import parse_value, scenario_to_toml, toml_value, value_text
from neurotrack.scenario.validation import validate_scenario

__all__ = [
    "ALPHA_MIN",
    "COVARIANCE_MAX",
    "DT_MAX",
    "DT_MIN",
    "DURATION_MAX",
    "MAGNITUDE_MAX",
    "MAX_STEPS",
    "MUJOCO_BODY_MIN",
    "NAME_MAX_BYTES",
    "NONE_WORD",
    "POSITIVE_MIN",
    "REFERENCE_DOC_INTRO",
    "SEED_LIMIT",
    "SPREAD_MIN",
    "TEXT_MAX",
    "VARIANCE_MIN",
    "CircleReference",
    "ControllerConfig",
    "ControllerKind",
    "DisturbanceConfig",
    "DisturbanceKind",
    "EstimatorConfig",
    "EstimatorKind",
    "Figure8Reference",
    "InitialConfig",
    "IntegratorKind",
    "LineReference",
    "Matrix2",
    "Matrix2PD",
    "Matrix3",
    "Matrix3PD",
    "MetricsConfig",
    "NoiseConfig",
    "PlantConfig",
    "PlantKind",
    "PlantWarning",
    "Pose",
    "Rate",
    "ReferenceConfig",
    "RobotConfig",
    "Scenario",
    "ScenarioError",
    "SensorsConfig",
    "SharpTurnReference",
    "SimConfig",
    "SimMode",
    "SinusoidReference",
    "StabilityWarning",
    "StdPose",
    "StdTwist",
    "TwistSource",
    "Vec2",
    "VelocityFilterKind",
    "WaypointsReference",
    "load_scenario",
    "parse_set",
    "parse_value",
    "preset_description",
    "preset_names",
    "preset_text",
    "scenario_reference_markdown",
    "scenario_to_toml",
    "split_assignment",
    "toml_value",
    "validate_file",
    "validate_scenario",
    "value_text",
    "with_overrides",
]
