"""What reading a scenario raises and warns, and how its messages quote a value.

:class:`ScenarioError` carries one message meant for the person who wrote the file; the
two warnings flag a valid scenario that the report's argument or the physics robot does
not fully cover.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from typing import Any

import tomli_w

from neurotrack.errors import InputError


class ScenarioError(InputError):
    """A scenario cannot be read or is invalid; the message says where and why."""


class StabilityWarning(UserWarning):
    """The chosen gains fall outside what the report's stability argument covers."""


class PlantWarning(UserWarning):
    """The physics robot cannot have the requested mass or yaw inertia."""


def _fmt(value: Any, limit: int = 80, _depth: int = 0) -> str:
    """A value as it would be written in TOML, on one line, shortened when long.

    Safe on any value a file or the Python API can give: a string's control and
    line-breaking characters are escaped, an integer too long for ``repr`` is described,
    and deep or long lists and tables stop at ``...``.
    """
    if _depth > 8:
        return "..."
    if isinstance(value, bool):
        text = "true" if value else "false"
    elif isinstance(value, int) and value.bit_length() > 256:
        # Too long to show anyway, and repr of more than 4300 digits raises ValueError.
        text = f"{'-' if value < 0 else ''}an integer of {_digits(abs(value)):,} digits"
    elif isinstance(value, (int, float)):
        text = repr(value)
    elif isinstance(value, str):
        text = _LINE_BREAKS.sub(_escape, tomli_w.dumps({"v": value})[4:-1])
    elif isinstance(value, (list, tuple, Mapping)):
        items = value.items() if isinstance(value, Mapping) else enumerate(value)
        parts: list[str] = []
        for key, item in items:
            part = _fmt(item, limit, _depth + 1)
            parts.append(f"{_key_text(key)} = {part}" if isinstance(value, Mapping) else part)
            if sum(len(p) + 2 for p in parts) > limit:
                break
        text = ("{" if isinstance(value, Mapping) else "[") + ", ".join(parts)
        text += "}" if isinstance(value, Mapping) else "]"
    else:
        text = _LINE_BREAKS.sub(_escape, repr(value))
    return text if len(text) <= limit else text[: limit - 3] + "..."


# Characters a terminal or str.splitlines may take as a line break, besides the ones
# tomli_w escapes (below U+0020): NEL, the C1 controls, the line and paragraph separators.
_LINE_BREAKS = re.compile("[\x00-\x1f\x7f-\x9f\u2028\u2029]")


def _escape(match: re.Match[str]) -> str:
    return f"\\u{ord(match.group()):04x}"


def _one_line(text: str) -> str:
    """``text`` with its control and line-breaking characters escaped as ``\\uXXXX``."""
    return _LINE_BREAKS.sub(_escape, text)


def _digits(n: int) -> int:
    """Number of decimal digits of n > 0, without converting it to a string."""
    digits = int(math.log10(n)) + 1
    # log10 rounds: correct by one either way.
    if n >= 10**digits:
        digits += 1
    elif n < 10 ** (digits - 1):
        digits -= 1
    return digits


_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")


def _key_text(part: object) -> str:
    """One part of a dotted key as TOML writes it: bare, or quoted when it must be.

    Quoting escapes control characters, so that an odd key in a file (``"a\\nb" = 1``)
    keeps a message on one line; a long part is shortened like a value.
    """
    text = str(part)
    return text if _BARE_KEY.fullmatch(text) and len(text) <= 80 else _fmt(text)
