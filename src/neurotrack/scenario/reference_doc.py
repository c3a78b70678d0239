"""The scenario reference, docs/scenarios.md, generated from the schema.

``python tools/gen_scenario_reference.py`` writes it and the test suite checks that it is
up to date, so the reference cannot drift from the models' defaults, bounds and
descriptions.
"""

from __future__ import annotations

import inspect
from typing import Any, Literal, get_args, get_origin

from pydantic import BaseModel
from pydantic.fields import FieldInfo

from neurotrack.scenario.fields import (
    _item_type,
    _list_words,
    _strip_none,
    _submodels,
    _tag,
    _unwrap,
)
from neurotrack.scenario.schema import (
    _ACCEPTS_NONE_WORD,
    MAX_STEPS,
    ActuatorConfig,
    ControllerConfig,
    DisturbanceConfig,
    EstimatorConfig,
    Matrix2,
    Matrix2PD,
    Matrix3,
    Matrix3PD,
    PurePursuitConfig,
    Scenario,
    SensorsConfig,
    SharpTurnReference,
    SimConfig,
    WaypointsReference,
)
from neurotrack.scenario.toml import toml_value

REFERENCE_DOC_INTRO = """\
Every key of a scenario file has a dotted name, `section.key`: `robot.mass` is the key
`mass` in the table `[robot]`. The same dotted names select what `--set` changes on the
command line, and what the `overrides` mapping of `neurotrack.load_scenario` changes in
Python:

```bash
neurotrack run report --set robot.mass=12 --set initial.pose=[-1.0,-1.0,0.0]
neurotrack run report --set reference.kind=figure8 --set reference.period=40
neurotrack run report --set sensors.pose_rate=none
```

- VALUE is read as a TOML value (`12`, `0.01`, `[1.0, 2.0]`, `"text"`, `true`); a bare
  word is a string, so `--set controller.kind=conventional` needs no quotes.
- A list or a matrix is set whole; there is no dotted name for one entry.
- Setting `reference.kind` to another kind drops the other `[reference]` keys of the file,
  so the new kind starts from its own defaults below; set its keys in the same command.
- A key whose default is set but that may be unset (its type says `or "none"`) is unset
  with the string `"none"`. A key whose default is *unset* is unset by leaving it out.
- The top-level keys `name` and `description` are not settable with `--set`.
- Overrides are applied before validation, so a bad value gets the same message as in a
  file, naming the dotted key. `neurotrack validate FILE` checks a file without running
  it, and `neurotrack show PRESET` prints a preset's commented file.

A key left out takes the default listed here; a whole table left out takes the defaults of
all its keys. Units are SI and angles are in rad. "number" accepts an integer too
(`3` for `3.0`); "integer" does not accept `3.0`. NaN and infinities are rejected
everywhere. Where a description says "None", it means the key is unset (left out).
"""

# Constraints that are checked by validators rather than field metadata, so that the
# generated reference can list them. The test suite checks that each names a real field.
_EXTRA_CONSTRAINTS: dict[tuple[type[BaseModel], str], str] = {
    (EstimatorConfig, "kappa"): "3 + κ > 0",
    (SharpTurnReference, "turn_angle"): "0 < |turn_angle| ≤ π",
    (WaypointsReference, "points"): "consecutive points distinct",
    (SimConfig, "duration"): f"≥ dt; duration / dt ≤ {MAX_STEPS:,} steps",
    (SimConfig, "mode"): '`"kinematic"` needs estimator.kind = `"oracle"`',
    (SensorsConfig, "twist_rate"): "1/(rate·dt) a whole number of steps",
    (SensorsConfig, "pose_rate"): "1/(rate·dt) a whole number of steps",
    (SensorsConfig, "twist_latency"): "< the number of steps of the run",
    (SensorsConfig, "pose_latency"): "< the number of steps of the run",
    (DisturbanceConfig, "frequency"): '> 0 when kind = `"sinusoid"`',
    (ControllerConfig, "b1"): "= d1 for the stability argument (else a warning)",
    (ControllerConfig, "d1"): "= b1 for the stability argument (else a warning)",
    (Scenario, "name"): "non-empty, no path separators",
    (ControllerConfig, "kind"): 'the kinematic loop takes only `"bioinspired"`, `"conventional"`',
    (ControllerConfig, "rate"): "1/(rate·dt) a whole number of steps; unset in the kinematic loop",
    (ControllerConfig, "v_min"): "< v_max",
    (ControllerConfig, "spec"): '`"module:Class"`',
    (PurePursuitConfig, "lookahead_min"): "≤ lookahead_max",
    (ActuatorConfig, "delay"): "a whole number of steps, shorter than the run",
    (ActuatorConfig, "wheel_speed_limit"): "needs robot.torque_limit",
}

_MATRICES: list[tuple[Any, str, str]] = [
    (Matrix2, "2×2 matrix", "symmetric, positive semi-definite"),
    (Matrix2PD, "2×2 matrix", "symmetric, positive definite"),
    (Matrix3, "3×3 matrix", "symmetric, positive semi-definite"),
    (Matrix3PD, "3×3 matrix", "symmetric, positive definite"),
]


def _matrix_kind(annotation: Any) -> tuple[str, str] | None:
    for alias, kind, constraint in _MATRICES:
        if annotation == alias:
            return kind, constraint
    return None


def _human_type(annotation: Any, metadata: list[Any]) -> str:
    """A field's type in words: "number", "list of 3 numbers", "2×2 matrix", ..."""
    if _ACCEPTS_NONE_WORD in metadata:
        rest = [m for m in metadata if m is not _ACCEPTS_NONE_WORD]
        return _human_type(annotation, rest) + ' or `"none"`'
    annotation = _strip_none(annotation)
    matrix = _matrix_kind(annotation)
    if matrix is not None:
        return matrix[0]
    annotation, more = _unwrap(annotation)
    metadata = metadata + more
    if _ACCEPTS_NONE_WORD in more:
        return _human_type(annotation, metadata)
    if annotation is bool:
        return "true or false"
    if annotation is float:
        return "number"
    if annotation is int:
        return "integer"
    if annotation is str:
        return "string"
    if get_origin(annotation) is Literal:
        choices = [f"`{toml_value(a)}`" for a in get_args(annotation)]
        return choices[0] if len(choices) == 1 else "one of: " + ", ".join(choices)
    if get_origin(annotation) is list:
        return _list_words(annotation, metadata)
    raise TypeError(f"no plain-words name for the annotation {annotation!r}")


def _bounds_text(metadata: list[Any]) -> str:
    """Numeric bounds from field metadata: "> 0", "≥ 0", "in [0, 1]", "in (0, 1)"."""
    lo = next(((m.gt, "(") for m in metadata if getattr(m, "gt", None) is not None), None)
    lo = lo or next(((m.ge, "[") for m in metadata if getattr(m, "ge", None) is not None), None)
    hi = next(((m.lt, ")") for m in metadata if getattr(m, "lt", None) is not None), None)
    hi = hi or next(((m.le, "]") for m in metadata if getattr(m, "le", None) is not None), None)
    if lo and hi:
        return f"in {lo[1]}{lo[0]:g}, {hi[0]:g}{hi[1]}"
    if lo:
        return f"{'>' if lo[1] == '(' else '≥'} {lo[0]:g}"
    if hi:
        return f"{'<' if hi[1] == ')' else '≤'} {hi[0]:g}"
    return ""


def _constraints(model: type[BaseModel], key: str, field: FieldInfo) -> str:
    annotation = _strip_none(field.annotation)
    parts: list[str] = []
    matrix = _matrix_kind(annotation)
    if matrix is not None:
        parts.append(matrix[1])
    else:
        inner, more = _unwrap(annotation)
        bounds = _bounds_text(list(field.metadata) + more)
        if bounds:
            parts.append(bounds)
        if get_origin(inner) is list:
            _, item_meta = _item_type(inner)
            item_bounds = _bounds_text(item_meta)
            if item_bounds:
                parts.append(f"each {item_bounds}")
    extra = _EXTRA_CONSTRAINTS.get((model, key))
    if extra:
        parts.append(extra)
    return "; ".join(parts) or "—"


def _default_text(field: FieldInfo) -> str:
    value = field.get_default(call_default_factory=True)
    if value is None:
        return "unset"
    return f"`{toml_value(value)}`"


def _cell(text: str) -> str:
    return text.replace("\n", " ").replace("|", "\\|")


def _docstring(model: type[BaseModel]) -> str:
    text = inspect.cleandoc(model.__doc__ or "")
    # reStructuredText literals to Markdown code.
    return text.replace("``", "`")


def _field_table(model: type[BaseModel], tagged: bool = False) -> list[str]:
    lines = [
        "| key | type | default | constraints | description |",
        "|---|---|---|---|---|",
    ]
    for key, field in model.model_fields.items():
        if _submodels(field.annotation):
            continue  # a section: it gets its own table
        # In a [reference] table the kind is what picks the model, so it must be given.
        default = "required" if tagged and key == "kind" else _default_text(field)
        row = [
            f"`{key}`",
            _human_type(field.annotation, list(field.metadata)),
            default,
            _constraints(model, key, field),
            field.description or "",
        ]
        lines.append("| " + " | ".join(_cell(c) for c in row) + " |")
    return lines


def scenario_reference_markdown() -> str:
    """A Markdown reference of the scenario file format, generated from the schema.

    One section per table of a scenario file (``[reference]`` with one subsection per
    kind); per key a row with its type in words, its default, its constraints (read from
    the field metadata and, for checks made by validators, from a table kept next to
    them) and its description, which gives the units. ``docs/scenarios.md`` is this text
    (``python tools/gen_scenario_reference.py`` writes it).

    Returns
    -------
    str
        Markdown text ending in a newline.
    """
    out = [
        "<!-- Generated by tools/gen_scenario_reference.py from the schema in "
        "src/neurotrack/scenario/schema.py.",
        "     Do not edit by hand: change the schema, then run "
        "`python tools/gen_scenario_reference.py`. -->",
        "",
        "# Scenario reference",
        "",
        REFERENCE_DOC_INTRO.rstrip("\n"),
        "",
        "## Top level",
        "",
        _docstring(Scenario),
        "",
        *_field_table(Scenario),
    ]
    for key, field in Scenario.model_fields.items():
        models = _submodels(field.annotation)
        if not models:
            continue
        out += ["", f"## [{key}]", ""]
        if len(models) == 1:
            out += [_docstring(models[0]), "", *_field_table(models[0])]
            for sub_key, sub_field in models[0].model_fields.items():
                for sub in _submodels(sub_field.annotation):
                    out += [
                        "",
                        f"### [{key}.{sub_key}]",
                        "",
                        _docstring(sub),
                        "",
                        *_field_table(sub),
                    ]
            continue
        default = field.get_default(call_default_factory=True)
        description = field.description or ""
        kinds = ", ".join(f"`{toml_value(_tag(m))}`" for m in models)
        out += [
            f"{description[:1].upper()}{description[1:]}. The key `kind` "
            f"chooses one of: {kinds}; each kind has its own keys, listed below, and a "
            f"`[{key}]` table must give its `kind`. Without a `[{key}]` table the "
            f"{key} is the default `kind = {toml_value(_tag(type(default)))}` with its "
            "defaults.",
        ]
        for model in models:
            out += [
                "",
                f"### {key}.kind = {toml_value(_tag(model))}",
                "",
                _docstring(model),
                "",
                *_field_table(model, tagged=True),
            ]
    return "\n".join(out) + "\n"
