"""Output directories: which path a command may write, and which it may replace.

Every directory a command writes is marked by a small manifest, ``neurotrack.json``
(:data:`MANIFEST`), that names its kind (:data:`KINDS`).  A command replaces only a path
that is absent, an empty directory, or a directory marked with its own kind; anything
else (a directory of the user's, a regular file, another kind of output, a directory
written before the marks existed) is refused with a message that names what is there,
unless the caller passes ``force``.  Paths that can never be an output (the empty path,
``.``, ``..``, the file system's root, the working directory and its ancestors, whose
replacement would delete the working directory) are refused even with ``force``.

The checks come before any work, so a bad ``--out`` costs nothing and changes nothing;
the writers check again just before they write.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from types import MappingProxyType

from neurotrack.atomic import publish_new_directory, write_atomic
from neurotrack.errors import InputError

MANIFEST = "neurotrack.json"
"""The name of the mark in every output directory."""

FORMAT = 1

KINDS = MappingProxyType(
    {
        "run": "a run (neurotrack run)",
        "comparison": "a comparison (neurotrack compare)",
        "montecarlo": "a Monte Carlo (neurotrack montecarlo)",
        "sweep": "a sweep (neurotrack sweep)",
        "benchmark": "a benchmark (neurotrack benchmark)",
        "tuned benchmark": "a tuned benchmark (neurotrack benchmark --tune-budget)",
        "tune": "a tuning study (neurotrack tune)",
    }
)
"""Kind -> how messages name it."""


class OutputError(InputError):
    """An output path the command may not write or replace (exit 2)."""


def manifest_text(kind: str) -> str:
    """The text of ``neurotrack.json`` for an output of ``kind``."""
    if kind not in KINDS:
        raise ValueError(f"unknown output kind {kind!r}; kinds: {', '.join(KINDS)}")
    return json.dumps({"neurotrack_output": kind, "format": FORMAT}, indent=2) + "\n"


def mark(directory: str | os.PathLike, kind: str) -> Path:
    """Write the manifest of ``kind`` into an existing ``directory`` (a plain write: the
    callers write inside a temporary directory that is published as a whole, or before
    any other file)."""
    path = Path(directory) / MANIFEST
    path.write_text(manifest_text(kind), encoding="utf-8")
    return path


OWN_MANIFESTS = MappingProxyType(
    {"sweep": "sweep.json", "tune": "tune.json", "tuned benchmark": "tuning/tuning.json"}
)
"""Kinds that resume in place and have their own manifest, which marks them too."""


def kind_of(path: str | os.PathLike) -> str | None:
    """The kind a directory's manifest names (``neurotrack.json``, or the manifest of
    :data:`OWN_MANIFESTS`), or None (no directory, no manifest, or one that is not ours)."""
    folder = Path(path)
    try:
        data = json.loads((folder / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        data = None
    kind = data.get("neurotrack_output") if isinstance(data, dict) else None
    if kind in KINDS:
        return kind
    for own, name in OWN_MANIFESTS.items():
        if (folder / name).is_file():
            return own
    return None


def check_path(out: str | os.PathLike, option: str = "--out") -> Path:
    """Refuse a path that can never be an output directory, before anything is touched.

    Raises
    ------
    OutputError
        The empty path, ``.``, a path ending in ``..``, the root, the working directory or
        one of its ancestors, a path below a file.
    """
    text = os.fspath(out)
    if not text.strip():
        raise OutputError(f"{option}: the path is empty; give a directory to write")
    path = Path(text)
    # pathlib gives "." and "/" the name "", and keeps ".." as a name.
    if path.name in ("", ".."):
        raise OutputError(
            f"{option} {text}: not a directory name (., .. and / cannot be replaced); "
            "give a new directory, e.g. out/run"
        )
    resolved = path.resolve()
    cwd = Path.cwd().resolve()
    if resolved == Path(resolved.anchor) or resolved == cwd or resolved in cwd.parents:
        raise OutputError(
            f"{option} {text}: is the working directory or one of its parents, which "
            "replacing it would delete; give a new directory, e.g. out/run"
        )
    # The nearest existing ancestor must be a directory, or nothing can be made below it.
    for parent in path.absolute().parents:
        if parent.exists():
            if not parent.is_dir():
                raise OutputError(
                    f"{option} {text}: {parent} is a file, so nothing can be written "
                    "inside it; give a path whose parents are directories"
                )
            break
    return path


def _entries(path: Path, limit: int = 3) -> str:
    try:
        names = sorted(p.name for p in path.iterdir())
    except OSError:
        return "its entries cannot be listed"
    shown = ", ".join(names[:limit]) + (", …" if len(names) > limit else "")
    return f"it holds {len(names)} entr{'y' if len(names) == 1 else 'ies'} ({shown})"


def claim(out: str | os.PathLike, kind: str, force: bool = False, option: str = "--out") -> Path:
    """Check that ``out`` may be written as an output of ``kind``.

    Allowed: an absent path; an empty directory; a directory whose manifest names
    ``kind``; with ``force``, anything that :func:`check_path` accepts.

    Returns
    -------
    Path

    Raises
    ------
    OutputError
        What is at ``out`` is not an output of ``kind``: the message says what it is and
        that ``--force`` replaces it.
    """
    if kind not in KINDS:
        raise ValueError(f"unknown output kind {kind!r}; kinds: {', '.join(KINDS)}")
    path = check_path(out, option)
    if force or not (path.exists() or path.is_symlink()):
        return path
    wanted = KINDS[kind]
    advice = "choose a new or empty directory, or add --force to replace it"
    if not path.is_dir() or path.is_symlink():
        what = "a symbolic link" if path.is_symlink() else "a file"
        raise OutputError(f"{option} {path}: is {what}, not {wanted}; {advice}")
    held = kind_of(path)
    if held == kind:
        return path
    try:
        empty = not any(path.iterdir())
    except OSError as exc:
        raise OutputError(f"{option} {path}: cannot be read ({exc.strerror or exc})") from None
    if empty:
        return path
    if held is not None:
        raise OutputError(f"{option} {path}: is {KINDS[held]}, not {wanted}; {advice}")
    raise OutputError(
        f"{option} {path}: exists and is not {wanted} (no {MANIFEST}); {_entries(path)}; {advice}"
    )


def remove(path: str | os.PathLike) -> None:
    """Remove what is at ``path`` (a file, a link or a directory tree), for a ``force``
    that starts an in-place output over; :func:`check_path` refuses what must never go."""
    target = check_path(path)
    if target.is_dir() and not target.is_symlink():
        shutil.rmtree(target)
    else:
        target.unlink(missing_ok=True)


def prepare_in_place(
    out_dir: str | os.PathLike,
    kind: str,
    manifest: str,
    identity: dict,
    force: bool = False,
) -> tuple[Path, dict | None]:
    """Make ``out_dir`` an output of ``kind`` that is written in place and resumed (a
    tuning study, a tuned benchmark), or find the one there.

    The directory is claimed (:func:`claim`; with ``force`` what is there is removed
    first); when new, it is marked and ``manifest`` (a path inside it) is written with
    ``identity``, a JSON-ready mapping that names the request.

    Returns
    -------
    out : Path
    held : dict or None
        None for a new directory; else the manifest's data (``None`` values for keys it
        lacks, or all of ``identity``'s keys set to None when it cannot be read), for the
        caller to compare with ``identity`` and word its own refusal.
    """
    out = claim(out_dir, kind, force)
    if force and (out.exists() or out.is_symlink()):
        remove(out)
    path = out / manifest
    text = json.dumps(identity, indent=2) + "\n"

    def build(folder: Path) -> None:
        (folder / manifest).parent.mkdir(parents=True, exist_ok=True)
        mark(folder, kind)
        write_atomic(folder / manifest, text)

    if not path.is_file():
        # One rename publishes the marked directory whole: a second process started on
        # the same --out at once either finds nothing (and its own rename then fails)
        # or the whole directory, never the mark without the manifest.
        if publish_new_directory(out, build):
            return out, None
        claim(out, kind)
        if not path.is_file():
            # A directory of this kind without its manifest: complete it in place.
            build(out)
            return out, None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        data = None
    if not isinstance(data, dict):
        data = {}
    return out, {key: data.get(key) for key in identity}
