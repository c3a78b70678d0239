"""Atomic files and directories: a reader sees the old content or the whole new one.

One implementation for every writer of the package: run directories, figures, animations,
sweep cells and tables, and the new directory of a tuning study, which several processes may
create at once (:func:`publish_new_directory`).  Text is UTF-8; every file is flushed to disk
(``fsync``) before the rename that publishes it, so that a crash never leaves a renamed but
empty file.
"""

from __future__ import annotations

import errno
import math
import os
import secrets
import shutil
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from pathlib import Path


def json_value(x: object) -> object:
    """``x`` as JSON can hold it: a non-finite float (JSON has no NaN) becomes ``None``."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def temp_file_beside(path: str | os.PathLike[str], suffix: str) -> tuple[int, str]:
    """Create a new, empty, hidden file in the directory of ``path``, for an atomic write.

    Unlike :func:`tempfile.mkstemp` (mode 0600) the file gets the mode of any new file
    (0666 less the umask), so that it keeps ordinary permissions once renamed to ``path``.

    Parameters
    ----------
    path : path
        The file the temporary one will replace.
    suffix : str
        End of the temporary file's name.

    Returns
    -------
    fd : int
        Open descriptor, for writing.
    name : str
        Path of the temporary file.
    """
    path = Path(path)
    for _ in range(100):
        name = path.parent / f".{path.stem}.{secrets.token_hex(6)}{suffix}"
        try:
            return os.open(name, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666), str(name)
        except FileExistsError:
            continue
    raise FileExistsError(f"no free temporary name beside {path}")


def _sync(path: str | os.PathLike[str]) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextmanager
def atomic_file(path: str | os.PathLike[str], suffix: str = ".tmp") -> Iterator[tuple[int, str]]:
    """Write one file atomically: a hidden temporary beside it, then one rename.

    Yields ``(fd, name)`` of the temporary file (see :func:`temp_file_beside`; the
    caller writes through ``fd`` or by name and closes ``fd``).  When the block succeeds
    the temporary is synced to disk and replaces ``path``; on any failure, an interrupt
    included, it is removed.  A reader sees the old file or the whole new one, never a part.
    """
    fd, tmp = temp_file_beside(path, suffix)
    try:
        yield fd, tmp
        _sync(tmp)
        os.replace(tmp, path)
    except BaseException:
        with suppress(FileNotFoundError):
            os.unlink(tmp)
        raise


def write_atomic(path: str | os.PathLike[str], data: str | bytes) -> Path:
    """Write ``data`` (text as UTF-8) to ``path`` through :func:`atomic_file`."""
    path = Path(path)
    with atomic_file(path, ".tmp") as (fd, _), os.fdopen(fd, "wb") as fh:
        fh.write(data.encode("utf-8") if isinstance(data, str) else data)
    return path


def _sync_tree(root: Path) -> None:
    for folder, _, files in os.walk(root):
        for name in files:
            _sync(os.path.join(folder, name))


def umask() -> int:
    """The process's file mode creation mask (read without changing it where Linux allows)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _new_directory(prefix: str, parent: Path) -> Path:
    """A fresh hidden directory with the mode of any new directory (0777 less the umask;
    :func:`tempfile.mkdtemp` gives 0700, which the published output would keep)."""
    tmp = Path(tempfile.mkdtemp(prefix=prefix, dir=parent))
    os.chmod(tmp, 0o777 & ~umask())
    return tmp


@contextmanager
def atomic_directory(out_dir: str | os.PathLike[str]) -> Iterator[Path]:
    """Build a directory in a fresh temporary sibling, then move it into place.

    Yields the temporary path; when the block succeeds its files are synced to disk and it
    replaces ``out_dir`` in one rename (an earlier ``out_dir`` is moved aside first and
    then removed), so a reader never sees a half-written directory and a failure leaves
    ``out_dir`` untouched.  On any failure, an interrupt included, nothing of the attempt
    is left behind; when two writers publish to one ``out_dir`` at once, the last one wins
    and neither leaves a temporary.  The published directory has the mode of a new
    directory (0777 less the umask).  Whether ``out_dir`` may be replaced at all is the
    caller's decision (:func:`neurotrack.outputs.claim`).
    """
    out = Path(out_dir)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = _new_directory(f".{out.name}.", out.parent)
    old: Path | None = None
    try:
        yield tmp
        _sync_tree(tmp)
        if out.exists() or out.is_symlink():
            old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old.", dir=out.parent))
            with suppress(FileNotFoundError):
                # Another writer may have moved it aside already: then there is nothing
                # to keep, and the rename below publishes this one.
                os.replace(out, old / out.name)
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        if old is not None and (old / out.name).exists() and not out.exists():
            # Put the earlier directory back: a failed publish must not lose it.
            with suppress(OSError):
                os.replace(old / out.name, out)
        raise
    finally:
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


def publish_new_directory(out_dir: str | os.PathLike[str], build: Callable[[Path], None]) -> bool:
    """Build a directory in a fresh temporary sibling and move it to ``out_dir`` only
    while ``out_dir`` is absent or an empty directory.

    Unlike :func:`atomic_directory` this never replaces content: for outputs that are
    created once and then written in place by several processes (a tuning study), the
    first writer's directory appears whole and the others find it.

    Parameters
    ----------
    out_dir : path
    build : callable
        Called with the temporary directory's path; writes the new directory's files.

    Returns
    -------
    bool
        True when this call published ``out_dir``; False, with nothing of the attempt
        left behind, when ``out_dir`` held something by then (another writer's directory,
        a file), for the caller to look at what is there.
    """
    out = Path(out_dir)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = _new_directory(f".{out.name}.", out.parent)
    try:
        build(tmp)
        _sync_tree(tmp)
        try:
            # rename(2) puts a directory only where nothing is or an empty directory is;
            # it refuses a non-empty directory and a file: the "only if new" test, made
            # by the kernel in one step.
            os.rename(tmp, out)
        except OSError as exc:
            if exc.errno in (errno.EEXIST, errno.ENOTEMPTY, errno.ENOTDIR, errno.EISDIR):
                return False
            raise
        return True
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
