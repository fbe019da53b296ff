"""Where results go: checked before any work, written whole, and never at the cost of a user's files.

Every command that writes a result directory (``dmpc run``, ``dmpc record --out``,
the experiments) or a result file (``dmpc train ...``) goes through this module:

- :func:`check_directory` / :func:`check_file` run *before* the work starts and
  refuse, with a message naming the path, what cannot or must not be written:
  a file where a directory is wanted (or the reverse), the working directory or
  one of its ancestors, a parent that cannot be written, and an existing
  non-empty directory or file (unless ``--force``).
- ``--force`` replaces only what dmpc itself wrote: a result directory carries a
  manifest (:data:`MANIFEST`) listing every file it holds, and a directory with
  no manifest, or with files the manifest does not list, is refused even with
  ``--force``, naming those files. Nothing the user put there is ever deleted.
- :func:`atomic_directory` writes into a fresh sibling ``NAME.partial-XXXX/``,
  adds the manifest, then swaps it into place; if the work fails the partial
  directory stays (its name says it is not complete) and ``NAME`` is untouched.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from cosim.config import ConfigError

#: the manifest file of every result directory dmpc writes: the files it holds
MANIFEST = ".dmpc-output.json"


class OutputError(ConfigError):
    """An output path cannot or must not be written; the message names it and why (exit code 2)."""


def _entries(directory: Path) -> set[str]:
    """Every file and directory below ``directory``, as relative POSIX paths."""
    out = set()
    for root, dirs, files in os.walk(directory):
        rel = Path(root).relative_to(directory)
        out.update((rel / d).as_posix() for d in dirs)
        out.update((rel / f).as_posix() for f in files)
    return out


def _manifest(directory: Path) -> set[str] | None:
    try:
        doc = json.loads((directory / MANIFEST).read_text())
        return set(doc["files"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _check_writable_parent(path: Path, what: str) -> None:
    parent = path.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise OutputError(f"{what} {str(path)!r}: {str(parent)!r} is a file, not a directory")
    try:  # a real probe: permission bits say nothing for root, nor for read-only mounts
        os.rmdir(tempfile.mkdtemp(prefix=".dmpc-probe-", dir=parent))
    except OSError as err:
        raise OutputError(f"{what} {str(path)!r}: cannot write into {str(parent)!r} ({err.strerror})") from None


def _check_not_cwd(path: Path, what: str) -> None:
    cwd = Path.cwd().resolve()
    if path == cwd or path in cwd.parents:
        raise OutputError(f"{what} {str(path)!r} is the working directory or one of its parents; "
                          "give a new directory")


def check_directory(out: str | Path, force: bool = False, what: str = "--out") -> Path:
    """The resolved result directory ``out``, or :class:`OutputError` naming why it cannot be used."""
    path = Path(out).expanduser().resolve()
    _check_not_cwd(path, what)
    if path.exists() and not path.is_dir():
        raise OutputError(f"{what} {str(out)!r} is a file; a result directory is written there")
    if path.is_dir() and any(path.iterdir()):
        if not force:
            raise OutputError(f"{what} {str(out)!r} exists and is not empty; choose a new directory, or pass "
                              "--force to replace an earlier result of dmpc there")
        listed = _manifest(path)
        if listed is None:
            raise OutputError(f"{what} {str(out)!r} was not written by dmpc (it has no {MANIFEST}); "
                              "refusing to replace it, even with --force")
        foreign = sorted(_entries(path) - listed - {MANIFEST})
        if foreign:
            shown = ", ".join(foreign[:5]) + (f" and {len(foreign) - 5} more" if len(foreign) > 5 else "")
            raise OutputError(f"{what} {str(out)!r} holds files dmpc did not write ({shown}); "
                              "refusing to replace it, even with --force")
    _check_writable_parent(path, what)
    return path


def check_file(out: str | Path, force: bool = False, what: str = "--out") -> Path:
    """The resolved result file ``out``, or :class:`OutputError` naming why it cannot be written."""
    path = Path(out).expanduser().resolve()
    if path.is_dir():
        raise OutputError(f"{what} {str(out)!r} is a directory; a file is written there")
    if path.exists() and not force:
        raise OutputError(f"{what} {str(out)!r} exists; choose a new file, or pass --force to overwrite it")
    _check_writable_parent(path, what)
    return path


def free_directory(base: str | Path) -> Path:
    """``base``, or the first of ``base-1``, ``base-2``, ... that does not exist (default locations)."""
    base = Path(base)
    if not base.exists():
        return base
    n = 1
    while (candidate := base.with_name(f"{base.name}-{n}")).exists():
        n += 1
    return candidate


@contextmanager
def atomic_directory(out: str | Path, force: bool = False) -> Iterator[Path]:
    """Yield a fresh ``out.partial-XXXX/`` to write into; on success it becomes ``out`` whole.

    ``out`` is checked again when the work is done (it may have changed meanwhile); if
    it can no longer be replaced, or the body raises, the partial directory stays and
    ``out`` is untouched.
    """
    path = check_directory(out, force)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f"{path.name}.partial-", dir=path.parent))
    yield tmp
    (tmp / MANIFEST).write_text(json.dumps({"files": sorted(_entries(tmp))}, indent=1) + "\n")
    try:
        check_directory(out, force)
    except OutputError as err:
        raise OutputError(f"{err}; the finished result is in {str(tmp)!r}") from None
    if path.exists():
        old = Path(tempfile.mkdtemp(prefix=f"{path.name}.old-", dir=path.parent))
        os.replace(path, old / path.name)
        os.replace(tmp, path)
        shutil.rmtree(old)
    else:
        os.replace(tmp, path)


def mark_directory(directory: Path) -> None:
    """Write the manifest of a result directory that is updated in place (a cache of results)."""
    (directory / MANIFEST).write_text(json.dumps({"files": sorted(_entries(directory) - {MANIFEST})},
                                                 indent=1) + "\n")
