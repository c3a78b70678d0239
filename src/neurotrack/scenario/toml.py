"""Scenarios as TOML text: reading a document or one value, writing values and scenarios.

:func:`toml_value` and :func:`value_text` are the one TOML value writer of the package
(scenario files, sweep tables and figure labels use them); :func:`parse_value` is the one
reader of a ``KEY=VALUE`` value (``--set`` and ``--grid``).
"""

from __future__ import annotations

import copy
import tomllib
from typing import Any

import tomli_w
from pydantic import BaseModel

from neurotrack.scenario.errors import ScenarioError
from neurotrack.scenario.schema import NONE_WORD, Scenario


def parse_value(raw: str) -> object:
    """Read the VALUE of a ``KEY=VALUE`` item as a TOML value, else as a bare string.

    ``3``, ``0.01``, ``[1.0, 2.0, 0.0]``, ``"text"``, ``true`` and ``nan`` are read as
    TOML; anything that is not valid TOML is the string itself, unchanged, so
    ``conventional`` needs no quotes.

    Parameters
    ----------
    raw : str
        The text after the ``=``.

    Returns
    -------
    object
        The value: a number, bool, string, list or table.
    """
    try:
        return tomllib.loads("v = " + raw)["v"]
    except tomllib.TOMLDecodeError:
        return raw


def _parse_toml(text: str, source: str) -> dict[str, Any]:
    """A TOML document as tables; ``ScenarioError`` naming ``source`` if it is not TOML."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: not valid TOML: {exc}") from None


def toml_value(value: Any) -> str:
    """One TOML value on one line: arrays and tables inline, scalars as tomli-w writes them."""
    # tomli_w spreads every array over several lines; a pose reads better on one.
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {toml_value(v)}" for k, v in value.items()) + "}"
    return tomli_w.dumps({"v": value})[4:-1]


def value_text(value: object) -> str:
    """A setting's value as tables and labels show it: strings bare, anything else as TOML."""
    if isinstance(value, str):
        return value
    return toml_value(value)


def _toml_data(model: BaseModel) -> dict[str, Any]:
    """A model's values by field, sections as nested dicts, ready for TOML.

    TOML has no null: an unset optional setting (``None``) is left out when that is its
    default, and written as ``"none"`` when its default is set (such keys accept it).
    """
    data: dict[str, Any] = {}
    for key, field in type(model).model_fields.items():
        value = getattr(model, key)
        if isinstance(value, BaseModel):
            data[key] = _toml_data(value)
        elif value is not None:
            data[key] = copy.deepcopy(value)
        elif field.default is not None:
            data[key] = NONE_WORD
    return data


def scenario_to_toml(scenario: Scenario) -> str:
    """Write a scenario as TOML with every setting spelled out.

    Unset optional settings (``None``) are left out, since TOML has no null; one whose
    default is set (``sensors.pose_rate``) is written as ``"none"``. Loading the text
    with :func:`load_scenario` gives back an equal :class:`Scenario`.

    Parameters
    ----------
    scenario : Scenario

    Returns
    -------
    str
        TOML text, one table per section; matrices are written as lists of rows.
    """
    lines = ["# neurotrack scenario with every setting resolved"]
    _table_lines(_toml_data(scenario), "", lines)
    return "\n".join(lines) + "\n"


def _table_lines(data: dict[str, Any], name: str, lines: list[str]) -> None:
    """Append a table's keys, then its sub-tables as ``[name.sub]`` headers, to ``lines``."""
    tables = {k: v for k, v in data.items() if isinstance(v, dict)}
    lines.extend(f"{key} = {toml_value(value)}" for key, value in data.items() if key not in tables)
    for key, table in tables.items():
        path = f"{name}.{key}" if name else key
        lines.append(f"\n[{path}]")
        _table_lines(table, path, lines)
