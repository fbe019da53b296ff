"""Plant models: the Modelica sources (``*.mo``) and the toolchain that builds them into FMUs.

The sources and the C templates are package data; the toolchain is
:mod:`fmus.modelica` (rumoca flattens, the DAE is solved for the derivatives),
:mod:`fmus.codegen` (CasADi C, modelDescription.xml, gcc, zip) and
:mod:`fmus.builder` (the ``dmpc fmu build`` step: rebuild only what changed,
validate). Importing this package loads neither rumoca nor CasADi: the runtime
(:mod:`cosim.plants`) only asks it where built FMUs live (:func:`build_dir`).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Optional

#: the package directory: Modelica sources and templates/
SOURCES = Path(__file__).resolve().parent
#: the shipped plant models: name -> Modelica file (model name = file stem)
SHIPPED = {"Unicycle": SOURCES / "Unicycle.mo", "DiffDriveRobot": SOURCES / "DiffDriveRobot.mo"}
FMI_VERSIONS = (2, 3)


def build_dir() -> Path:
    """Where built FMUs go and are looked up.

    ``$DMPC_FMU_DIR`` if set; in a source checkout (an editable install, the
    repository's ``pyproject.toml`` beside this package) ``fmus/build``; otherwise
    ``$XDG_CACHE_HOME/dmpc-cosim/fmus`` (default ``~/.cache``), since an installed
    package directory is no place for build output.
    """
    env = os.environ.get("DMPC_FMU_DIR")
    if env:
        return Path(env).expanduser()
    if (SOURCES.parent / "pyproject.toml").is_file():
        return SOURCES / "build"
    cache = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(cache) / "dmpc-cosim" / "fmus"


def fmu_path(model: str, fmi: int = 2, directory: Optional[Path] = None) -> Path:
    """Where the build puts ``model`` for FMI ``fmi``: ``<dir>/<model>.fmu`` (2.0), ``<dir>/fmi3/<model>.fmu``."""
    d = build_dir() if directory is None else Path(directory)
    return d / f"{model}.fmu" if fmi == 2 else d / f"fmi{fmi}" / f"{model}.fmu"
