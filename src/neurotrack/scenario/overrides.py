"""Overrides: dotted ``section.key`` assignments applied to a scenario's tables.

The command line's ``--set section.key=VALUE`` (:func:`parse_set`) and the ``overrides``
mapping of ``load_scenario`` and :func:`with_overrides` both land here. Overrides change
the raw tables before validation, so a bad value gets the same message as in a file.

The last part of a key may index a list: ``controller.lqr.q[1]=3.0`` sets the second
entry of ``q`` and keeps the others (the list as the tables hold it, or its default), so
a tuner can draw one weight of a diagonal at a time.
"""

from __future__ import annotations

import copy
import re
from collections.abc import Mapping, Sequence
from typing import Any

from pydantic import BaseModel

from neurotrack.scenario.errors import ScenarioError, _fmt
from neurotrack.scenario.fields import _submodels, _tag
from neurotrack.scenario.schema import CircleReference, Scenario
from neurotrack.scenario.toml import _check_nesting, parse_value
from neurotrack.scenario.validation import validate_scenario

# At most 18 digits, so that int() never meets a number too long to convert; a longer
# index is no list entry, and validation reports the key as unknown.
_INDEXED = re.compile(r"^(\w+)\[([0-9]{1,18})\]$")


def split_assignment(item: str) -> tuple[str, str] | None:
    """Split ``"section.key=TEXT"`` into the normalised dotted key and the text.

    Returns None when there is no ``=`` or the key is not a dotted path of non-empty
    names (the caller words the error for its own option).
    """
    key, sep, text = item.partition("=")
    parts = [p.strip() for p in key.split(".")]
    if not sep or len(parts) < 2 or not all(parts):
        return None
    return ".".join(parts), text


def parse_set(items: Sequence[str]) -> dict[str, object]:
    """Parse command-line overrides of the form ``section.key=VALUE``.

    VALUE is read by :func:`~neurotrack.scenario.toml.parse_value`: as a TOML value (``3``,
    ``0.01``, ``[1.0, 2.0, 0.0]``, ``"text"``, ``true``, ``nan``); anything that is not
    valid TOML is taken as a bare string, so ``controller.kind=conventional`` needs no
    quotes. A later item for the same key wins.

    Parameters
    ----------
    items : sequence of str
        The ``KEY=VALUE`` items, in order.

    Returns
    -------
    dict
        Dotted key -> parsed value.

    Raises
    ------
    ScenarioError
        If an item has no ``=``, or its key is not a dotted ``section.key`` path.
    """
    out: dict[str, object] = {}
    for item in items:
        split = split_assignment(item)
        if split is None:
            raise ScenarioError(
                f"malformed override {item!r}: expected KEY=VALUE with a dotted key "
                "such as robot.mass=12.0 or initial.pose=[0.0,-1.0,0.0]"
            )
        key, text = split
        out[key] = parse_value(text)
    return out


def with_overrides(
    scenario: Scenario, overrides: Mapping[str, object], source: str = "overrides"
) -> Scenario:
    """A validated copy of a scenario with dotted-key overrides applied.

    Parameters
    ----------
    scenario : Scenario
    overrides : mapping
        Dotted key -> value, as for :func:`neurotrack.scenario.load_scenario`.
    source : str
        Where the overrides came from, for the error message.

    Raises
    ------
    ScenarioError
        If an override does not fit the schema.
    """
    data = _apply_overrides(scenario.model_dump(), overrides, source)
    return validate_scenario(data, source)


def _check_override_shape(overrides: object, source: str) -> None:
    """``ScenarioError`` unless ``overrides`` maps dotted-key strings to values of sane depth.

    The Python API takes any object here, so this says plainly what was expected rather
    than failing on the first string method a key lacks.
    """
    if not isinstance(overrides, Mapping):
        raise ScenarioError(
            f"{source}: overrides must be a mapping of dotted keys to values, such as "
            f'{{"robot.mass": 12.0}} (got {type(overrides).__name__} {_fmt(overrides)})'
        )
    for key, value in overrides.items():
        if not isinstance(key, str):
            raise ScenarioError(
                f"{source}: override key {_fmt(key)} is a {type(key).__name__}; keys are "
                'dotted names such as "robot.mass" or "controller.lqr.q[1]"'
            )
        _check_nesting(value, source, key)


def _check_override_path(key: str, source: str) -> list[str]:
    """The parts of a dotted key; ``ScenarioError`` if it is malformed or sets into a value."""
    parts = key.split(".")
    if not all(parts):
        raise ScenarioError(
            f"{source}: malformed override key {_fmt(key)}: expected a dotted name such as "
            '"robot.mass"'
        )
    models: list[type[BaseModel]] = [Scenario]
    for depth, part in enumerate(parts[:-1]):
        fields = [m.model_fields[part] for m in models if part in m.model_fields]
        if not fields:
            # An unknown key is reported by validation, together with the allowed keys.
            break
        models = [sub for f in fields for sub in _submodels(f.annotation)]
        if not models:
            prefix = ".".join(parts[: depth + 1])
            raise ScenarioError(
                f"{source}: cannot set {key!r}: {prefix!r} is a value, not a section"
            )
    return parts


def _apply_overrides(
    data: dict[str, Any], overrides: Mapping[str, object], source: str
) -> dict[str, Any]:
    """A copy of raw scenario tables with every override set at its dotted key.

    Setting ``reference.kind`` to another kind than the tables' drops their other
    reference keys, so the new kind starts from its own defaults.
    """
    _check_override_shape(overrides, source)
    data = copy.deepcopy(data)
    paths = {key: _check_override_path(key, source) for key in overrides}
    if any(parts[0] == "reference" for parts in paths.values()):
        # An absent [reference] means the default circle, so keys set on it refer to it.
        data.setdefault("reference", {"kind": _tag(CircleReference)})
        base = data["reference"]
        if (
            "reference.kind" in overrides
            and isinstance(base, dict)
            and base.get("kind") != overrides["reference.kind"]
        ):
            data["reference"] = {}
    for key, value in overrides.items():
        parts = paths[key]
        node = data
        for depth, part in enumerate(parts[:-1]):
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                prefix = ".".join(parts[: depth + 1])
                raise ScenarioError(
                    f"{source}: cannot set {key!r}: {prefix} is {_fmt(child)}, not a table"
                )
            node = child
        _set_entry(node, parts, value, key, source)
    return data


def _list_default(parts: list[str], key: str, source: str) -> object:
    """The schema's default of the list a key ``section.….name[i]`` indexes."""
    models: list[type[BaseModel]] = [Scenario]
    for part in parts[:-1]:
        models = [
            sub
            for m in models
            if part in m.model_fields
            for sub in _submodels(m.model_fields[part].annotation)
        ]
    name = parts[-1].partition("[")[0]
    fields = [m.model_fields[name] for m in models if name in m.model_fields]
    if not fields:
        section = ".".join(parts[:-1])
        raise ScenarioError(f"{source}: cannot set {key!r}: {section} has no key {name!r}")
    return fields[0].get_default(call_default_factory=True)


def _set_entry(
    node: dict[str, Any], parts: list[str], value: object, key: str, source: str
) -> None:
    """``node[name] = value``, or one entry of a list for a last part ``name[i]``."""
    indexed = _INDEXED.match(parts[-1])
    if indexed is None:
        node[parts[-1]] = value
        return
    name, index = indexed.group(1), int(indexed.group(2))
    entries = node[name] if name in node else _list_default(parts, key, source)
    if not isinstance(entries, list):
        raise ScenarioError(f"{source}: cannot set {key!r}: {name} is {_fmt(entries)}, not a list")
    if not entries:
        raise ScenarioError(f"{source}: cannot set {key!r}: {name} is empty; set it whole")
    if index >= len(entries):
        raise ScenarioError(
            f"{source}: cannot set {key!r}: {name} has {len(entries)} entries "
            f"(indices 0 to {len(entries) - 1})"
        )
    node[name] = [*entries[:index], value, *entries[index + 1 :]]
