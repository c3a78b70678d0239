"""Scenarios as TOML text: reading a document or one value, writing values and scenarios.

:func:`toml_value` and :func:`value_text` are the one TOML value writer of the package
(scenario files, sweep tables and figure labels use them); :func:`parse_value` is the one
reader of a ``KEY=VALUE`` value (``--set`` and ``--grid``).
"""

from __future__ import annotations

import copy
import re
import tomllib
from typing import Any

import tomli_w
from pydantic import BaseModel

from neurotrack.scenario.errors import ScenarioError, _key_text, _one_line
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
    except (tomllib.TOMLDecodeError, RecursionError, ValueError):
        # Nesting deeper than Python's stack and integers of more than 4300 digits are
        # not read either (RecursionError, ValueError), so they are strings too.
        return raw


NESTING_MAX = 8
"""Deepest nesting of tables and lists a scenario may have (``reference.points[i]`` needs 4)."""


def _parse_toml(text: str, source: str) -> dict[str, Any]:
    """A TOML document as tables; ``ScenarioError`` naming ``source`` if it is not TOML.

    Beyond syntax errors, a document is refused if its arrays or inline tables nest deeper
    than the parser's stack, if an integer has more digits than Python converts (4300; TOML
    integers are 64-bit anyway), or if it nests deeper than :data:`NESTING_MAX`.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: not valid TOML: {exc}") from None
    except RecursionError:
        deep = next(
            (n for n, line in enumerate(text.splitlines(), 1) if _brackets(line) > NESTING_MAX),
            None,
        )
        where = f" at line {deep}" if deep else ""
        raise ScenarioError(
            f"{source}: not valid TOML for a scenario: arrays or inline tables{where} nest "
            "too deeply to read (a scenario needs at most 4 levels)"
        ) from None
    except ValueError:
        # tomllib converts integers with int(), which refuses more than 4300 digits.
        long = re.search(r"[0-9_]{4300,}", text)
        where = f" at line {text.count(chr(10), 0, long.start()) + 1}" if long else ""
        raise ScenarioError(
            f"{source}: not valid TOML for a scenario: an integer{where} has more than 4300 "
            "digits (TOML integers are 64-bit)"
        ) from None
    _check_nesting(data, source)
    return data


def _brackets(line: str) -> int:
    """How many arrays and inline tables a line opens (strings ignored: a rough count)."""
    return line.count("[") + line.count("{")


def _check_nesting(value: object, source: str, key: str = "") -> None:
    """``ScenarioError`` naming the key where ``value`` nests deeper than NESTING_MAX.

    Iterative, so that it cannot itself run out of stack on a value built in Python.
    """
    stack: list[tuple[object, str, int]] = [(value, key, 0)]
    while stack:
        node, path, depth = stack.pop()
        if isinstance(node, dict):
            children = [
                (v, f"{path}.{_key_text(k)}" if path else _key_text(k)) for k, v in node.items()
            ]
        elif isinstance(node, (list, tuple)):
            children = [(v, f"{path}[{i}]") for i, v in enumerate(node)]
        else:
            continue
        if depth >= NESTING_MAX:
            shown = _one_line(path if len(path) <= 80 else path[:77] + "...")
            raise ScenarioError(
                f"{source}: {shown or '(top level)'}: nested deeper than {NESTING_MAX} levels "
                "of tables and lists; a scenario needs at most 4"
            )
        stack.extend((child, child_path, depth + 1) for child, child_path in children)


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
