"""Loading a scenario: a preset or a file, with overrides, validated."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

from neurotrack.scenario.errors import ScenarioError, _one_line
from neurotrack.scenario.overrides import _apply_overrides
from neurotrack.scenario.presets import preset_text
from neurotrack.scenario.schema import Scenario
from neurotrack.scenario.toml import _parse_toml
from neurotrack.scenario.validation import validate_scenario


def _read_file(path: Path) -> str:
    """A scenario file's text; ``ScenarioError`` naming the path if it cannot be read."""
    shown = _one_line(str(path))
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ScenarioError(f"{shown}: file not found") from None
    except IsADirectoryError:
        raise ScenarioError(f"{shown}: is a directory, not a scenario file") from None
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{shown}: not a UTF-8 text file ({exc.reason})") from None
    except OSError as exc:
        raise ScenarioError(f"{shown}: cannot read the file ({exc.strerror})") from None
    except ValueError:
        # The operating system takes no path with a NUL character in it.
        raise ScenarioError(f"{shown}: not a valid path (it contains a NUL character)") from None


def _is_path(name_or_path: str | os.PathLike) -> bool:
    """Whether ``load_scenario`` takes its argument as a path rather than a preset name."""
    if isinstance(name_or_path, os.PathLike):
        return True
    text = str(name_or_path)
    seps = {"/", os.sep} | ({os.altsep} if os.altsep else set())
    # A directory that happens to share a preset's name must not shadow the preset.
    return text.endswith(".toml") or any(s in text for s in seps) or Path(text).is_file()


def load_scenario(
    name_or_path: str | os.PathLike, overrides: Mapping[str, object] | None = None
) -> Scenario:
    """Load a preset or a scenario file, apply overrides and validate.

    Parameters
    ----------
    name_or_path : str or path-like
        A preset name (see :func:`~neurotrack.scenario.presets.preset_names`) or a path
        to a TOML file. It is taken as a path when it is path-like, ends in ``.toml``,
        contains a path separator or names an existing file.
    overrides : mapping, optional
        Dotted key -> value, e.g. ``{"robot.mass": 12.0}`` (see
        :func:`~neurotrack.scenario.overrides.parse_set`),
        applied to the file's contents before validation. Setting ``reference.kind`` to
        another kind than the file's drops the file's other reference keys, so the new
        kind starts from its own defaults.

    Returns
    -------
    Scenario
        Its ``name`` is the file's ``name``, else the preset name or the file stem.

    Raises
    ------
    ScenarioError
        If the file is missing, unreadable or not valid TOML, the preset is unknown,
        an override does not fit the schema, or the result is not a valid scenario.
    """
    if _is_path(name_or_path):
        path = Path(name_or_path)
        # Every message starts with the source: a newline in a path must not split it.
        source, stem = _one_line(str(path)), path.stem
        text = _read_file(path)
    else:
        stem = str(name_or_path)
        source = f"preset {stem!r}"
        text = preset_text(stem)
    data = _parse_toml(text, source)
    data.setdefault("name", stem)
    if overrides is not None:
        data = _apply_overrides(data, overrides, source)
    return validate_scenario(data, source)


def validate_file(path: str | os.PathLike) -> Scenario:
    """Load and validate one scenario file.

    The argument is always a path, never a preset name; otherwise this is
    :func:`load_scenario` without overrides, with the same errors and warnings.

    Parameters
    ----------
    path : str or path-like
        A TOML scenario file.

    Returns
    -------
    Scenario

    Raises
    ------
    ScenarioError
        If the file is missing, unreadable or not valid TOML, or does not fit the
        schema; the message starts with the path and names every offending key.

    Warns
    -----
    StabilityWarning
        If the bioinspired law's bounds b1 and d1 differ.
    """
    return load_scenario(Path(path))
