"""Validating raw scenario tables, with every problem worded for the file's author.

pydantic reports each problem as a location and an error type; :func:`validate_scenario`
turns them into one :class:`~neurotrack.scenario.errors.ScenarioError` with a line per
problem, ``  <dotted.key>: <problem> (got <value>)``: the dotted key as the file spells it
(the discriminator tag of a reference hidden), what was expected in plain words, the
allowed keys and a guess for a misspelt one.
"""

from __future__ import annotations

import difflib
from collections.abc import Mapping, Sequence
from typing import Any, Literal, NamedTuple, get_args, get_origin

from pydantic import BaseModel, ValidationError

from neurotrack.scenario.errors import ScenarioError, _fmt, _key_text
from neurotrack.scenario.fields import (
    _item_type,
    _list_words,
    _submodels,
    _tag,
    _unwrap,
    _value_bounds,
)
from neurotrack.scenario.schema import _ACCEPTS_NONE_WORD, _CROSS_SECTION, NONE_WORD, Scenario


def validate_scenario(data: Mapping[str, Any], source: str) -> Scenario:
    """Validate raw scenario data (as read from TOML) into a :class:`Scenario`.

    Parameters
    ----------
    data : mapping
        Nested tables of the scenario.
    source : str
        Where the data came from (a file path, ``"preset 'report'"``); it starts the
        error message.

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        Listing every problem on its own line as ``  <dotted.key>: <problem> (got <value>)``.
        The checks across sections (sensor rates against ``sim.dt``, latencies against the
        step count, ``sim.mode`` against ``estimator.kind``) run once every section is
        valid on its own.

    Warns
    -----
    StabilityWarning
        If the bioinspired law's bounds b1 and d1 differ.
    """
    try:
        return Scenario.model_validate(dict(data))
    except ValidationError as exc:
        lines = [_describe_error(err) for err in exc.errors(include_url=False)]
        raise ScenarioError(f"{source}: invalid scenario\n" + "\n".join(lines)) from None


class _Where(NamedTuple):
    """What an error location points at in the schema."""

    key: str  # dotted key as the user writes it, e.g. "reference.points[1]"
    section: type[BaseModel]  # model holding the last key
    section_key: str  # dotted key of that model, "" at the top level
    section_tagged: bool  # the section is a union member chosen by its kind
    annotation: Any  # annotation of the value at the location, None if unknown
    metadata: list[Any]  # its constraints (lengths, bounds)


def _locate(loc: Sequence[Any]) -> _Where:
    key, section_key, section_tagged = "", "", False
    section: type[BaseModel] = Scenario
    annotation: Any = None
    metadata: list[Any] = []
    model: type[BaseModel] | None = Scenario
    tagged = False
    items = list(loc)
    i = 0
    while i < len(items):
        item = items[i]
        i += 1
        if isinstance(item, int):
            key += f"[{item}]"
            annotation, metadata = _item_type(annotation)
            continue
        section, section_key, section_tagged = model or Scenario, key, tagged
        part = _key_text(item)
        key = f"{key}.{part}" if key else part
        if model is None or item not in model.model_fields:
            model, annotation, metadata = None, None, []
            continue
        field = model.model_fields[item]
        annotation, metadata = field.annotation, list(field.metadata)
        subs = _submodels(annotation)
        model = subs[0] if len(subs) == 1 else None
        tagged = False
        if len(subs) > 1 and i < len(items):
            # pydantic puts the discriminator's tag into the location; hide it.
            by_tag = {_tag(m): m for m in subs}
            if items[i] in by_tag:
                model, tagged = by_tag[items[i]], True
                i += 1
    return _Where(key, section, section_key, section_tagged, annotation, metadata)


def _allowed_keys(where: _Where) -> str:
    place = f"in [{where.section_key}]" if where.section_key else "at the top level"
    if where.section_tagged:
        place += f" for kind = {_fmt(_tag(where.section))}"
    return f"allowed keys {place}: {', '.join(where.section.model_fields)}"


def _expected(annotation: Any, metadata: list[Any]) -> str:
    """Plain-words description of what a value of this annotation looks like."""
    annotation, more = _unwrap(annotation)
    metadata = metadata + more
    if _ACCEPTS_NONE_WORD in metadata:
        members = [a for a in get_args(annotation) if a is not type(None)]
        return " or ".join(_expected(m, []) for m in members) + f", or {_fmt(NONE_WORD)}"
    if annotation is bool:
        return "true or false"
    if annotation is float:
        return "a number"
    if annotation is int:
        return "an integer"
    if annotation is str:
        return "a string"
    if get_origin(annotation) is Literal:
        choices = [_fmt(a) for a in get_args(annotation)]
        return choices[0] if len(choices) == 1 else "one of " + ", ".join(choices)
    if get_origin(annotation) is list:
        return "a " + _list_words(annotation, metadata)
    members = [a for a in get_args(annotation) if a is not type(None)]
    if members and len(members) < len(get_args(annotation)):
        return " or ".join(_expected(m, metadata) for m in members) + ", or leave the key out"
    return "a value of another type"


_BOUNDS = {
    "greater_than": (">", "gt"),
    "greater_than_equal": (">=", "ge"),
    "less_than": ("<", "lt"),
    "less_than_equal": ("<=", "le"),
}


def _range_words(metadata: list[Any]) -> str | None:
    """ "in [lo, hi]" (brackets open where the bound is strict), or None if a side is free."""
    lo, hi = _value_bounds(metadata)
    if lo is None or hi is None:
        return None
    return f"in {lo[1]}{lo[0]:g}, {hi[0]:g}{hi[1]}"


def _describe_error(err: Mapping[str, Any]) -> str:
    kind, value = err["type"], err.get("input")
    where = _locate(err["loc"])
    key, show_value = where.key, True
    if kind == "extra_forbidden":
        unknown = str(err["loc"][-1])
        guess = difflib.get_close_matches(unknown, list(where.section.model_fields), n=1)
        hint = f" (did you mean {guess[0]!r}?)" if guess else ""
        problem = f"unknown key{hint}; {_allowed_keys(where)}"
    elif kind in ("union_tag_invalid", "union_tag_not_found"):
        tags = ", ".join(str(_tag(m)) for m in _submodels(where.annotation))
        key = f"{key}.kind"
        if kind == "union_tag_invalid":
            problem, value = f"unknown kind; allowed kinds: {tags}", err["ctx"]["tag"]
        else:
            problem, show_value = f"missing; allowed kinds: {tags}", False
    elif kind == "literal_error":
        problem = f"must be {_expected(where.annotation, where.metadata)}"
    elif kind in _BOUNDS:
        comparison, bound_key = _BOUNDS[kind]
        problem = "must be " + (
            _range_words(where.metadata) or f"{comparison} {err['ctx'][bound_key]:g}"
        )
    elif kind == "string_too_long":
        problem = f"must be at most {err['ctx']['max_length']:,} characters"
    elif kind == "finite_number":
        problem = "must be a finite number"
    elif kind in ("model_type", "model_attributes_type", "dict_type"):
        problem = "expected a table (a [section] of key = value lines)"
    elif kind in ("value_error", "assertion_error"):
        problem = str(err["ctx"]["error"])
        show_value = not isinstance(value, Mapping)
    elif kind == _CROSS_SECTION:
        problem = err["ctx"]["problem"]
    elif kind == "missing":
        problem, show_value = "missing", False
    elif where.annotation is not None and kind.endswith(
        ("_type", "_parsing", "too_short", "too_long")
    ):
        problem = f"expected {_expected(where.annotation, where.metadata)}"
    else:
        problem = err["msg"][:1].lower() + err["msg"][1:]
    got = f" (got {_fmt(value)})" if show_value else ""
    return f"  {key or '(top level)'}: {problem}{got}"
