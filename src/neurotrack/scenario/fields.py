"""Reading the schema's annotations: which models a field holds, its item type, its lengths.

The error messages (``validation``), the override paths (``overrides``) and the generated
reference (``reference_doc``) all walk the schema through these, so that they agree on
what a field is.
"""

from __future__ import annotations

from typing import Annotated, Any, get_args, get_origin

from pydantic import BaseModel
from pydantic.fields import FieldInfo


def _submodels(annotation: Any) -> list[type[BaseModel]]:
    """The model classes an annotation can hold (one section, or a union's members)."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return [annotation]
    return [m for arg in get_args(annotation) for m in _submodels(arg)]


def _tag(model: type[BaseModel]) -> object:
    """The ``kind`` a member of a tagged union is chosen by."""
    return model.model_fields["kind"].default


def _item_type(annotation: Any) -> tuple[Any, list[Any]]:
    """A list annotation's item annotation and its constraints; ``(None, [])`` if not a list."""
    annotation, _ = _unwrap(_strip_none(annotation))
    args = get_args(annotation) if get_origin(annotation) is list else ()
    if not args:
        return None, []
    return _unwrap(args[0])


def _strip_none(annotation: Any) -> Any:
    """``X | None`` -> ``X``; anything else unchanged."""
    members = [a for a in get_args(annotation) if a is not type(None)]
    if get_origin(annotation) is not Annotated and len(members) == 1 < len(get_args(annotation)):
        return members[0]
    return annotation


def _unwrap(annotation: Any) -> tuple[Any, list[Any]]:
    """``Annotated[X, ...]`` -> ``(X, its constraints)``; anything else -> ``(it, [])``."""
    metadata: list[Any] = []
    if get_origin(annotation) is Annotated:
        annotation, *extra = get_args(annotation)
        for e in extra:
            metadata.extend(e.metadata if isinstance(e, FieldInfo) else [e])
    return annotation, metadata


def _value_bounds(
    metadata: list[Any],
) -> tuple[tuple[float, str] | None, tuple[float, str] | None]:
    """The lower and upper bound among the constraints, each ``(value, bracket)`` or None.

    The bracket is ``"["``/``"]"`` for an inclusive bound (ge, le) and ``"("``/``")"`` for a
    strict one (gt, lt), as an interval is written.
    """

    def first(attr: str, bracket: str) -> tuple[float, str] | None:
        return next(
            ((getattr(m, attr), bracket) for m in metadata if getattr(m, attr, None) is not None),
            None,
        )

    return first("ge", "[") or first("gt", "("), first("le", "]") or first("lt", ")")


def _length_bounds(metadata: list[Any]) -> tuple[int | None, int | None]:
    """``(min_length, max_length)`` among the constraints, None where not set."""
    lo = next((m.min_length for m in metadata if hasattr(m, "min_length")), None)
    hi = next((m.max_length for m in metadata if hasattr(m, "max_length")), None)
    return lo, hi


def _list_words(annotation: Any, metadata: list[Any]) -> str:
    """Plain words for a list annotation: "list of 3 numbers", "list of [x, y] pairs"."""
    item, item_meta = _item_type(annotation)
    item_lo, item_hi = _length_bounds(item_meta)
    if item is float:
        things = "numbers"
    elif get_origin(item) is list and item_lo == item_hi == 2:
        things = "[x, y] pairs"
    else:
        things = "items"
    lo, hi = _length_bounds(metadata)
    if lo is not None and lo == hi:
        return f"list of {lo} {things}"
    if lo is not None:
        return f"list of at least {lo} {things}"
    return f"list of {things}"
