"""The shipped data (scenarios, network profiles, codec models), found by name in a checkout or an install.

The files live in the repository's ``configs/`` and are installed as the package
``cosim.configs``; :func:`importlib.resources.files` finds them either way, so
nothing depends on where the source tree is. A *name* is a plain file stem
(``lab_wifi``, ``paper_example_n2``, ``autoencoder``): letters, digits, ``_``,
``-`` and ``.``, never a path, so a name cannot reach outside the shipped data.
"""

from __future__ import annotations

import re
from importlib.resources import files
from pathlib import Path

from dmpc.errors import ConfigError

_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]*$")
#: kind -> (folder in configs/, file suffix)
KINDS = {"scenario": ("scenarios", ".yaml"), "network": ("networks", ".yaml"), "model": ("models", ".json")}


def root() -> Path:
    """The directory of the shipped data (``configs/`` of a checkout, ``cosim/configs`` of an install)."""
    return Path(str(files("cosim.configs")))


def is_name(text: str) -> bool:
    """Whether ``text`` is a plain name (not a path)."""
    return bool(_NAME.match(text)) and ".." not in text


def names(kind: str) -> list[str]:
    """The shipped names of one kind, sorted."""
    folder, suffix = KINDS[kind]
    return sorted(p.name[: -len(suffix)] for p in (root() / folder).glob(f"*{suffix}"))


def shipped(kind: str, name: str, field: str) -> Path:
    """The shipped file of ``kind`` called ``name``; ConfigError naming ``field`` and the choices."""
    folder, suffix = KINDS[kind]
    stem = name[: -len(suffix)] if name.endswith(suffix) else name
    if not is_name(stem):
        raise ConfigError(f"{field}: {name!r} is not a {kind} name (letters, digits, _ - .); "
                          f"give a file path ending in {suffix} to use your own")
    path = root() / folder / f"{stem}{suffix}"
    if not path.is_file():
        raise ConfigError(f"{field}: no shipped {kind} {stem!r} (shipped: {', '.join(names(kind))})")
    return path
