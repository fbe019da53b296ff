"""The build step behind ``make fmus`` / ``dmpc fmu build``: shipped Modelica models -> fmus/build/.

Each model is built for FMI 2.0 (``fmus/build/<Model>.fmu``) and FMI 3.0
(``fmus/build/fmi3/<Model>.fmu``), validated with ``fmpy.validation.validate_fmu``
(a build with any problem fails), and recorded in ``fmus/build/.stamp.json`` with
a digest of everything it was made from: its ``.mo`` file, the C templates, the
generator modules and the versions of rumoca, CasADi, fmpy and gcc. A model whose
digest is unchanged and whose FMUs exist is not rebuilt.
"""

from __future__ import annotations

import hashlib
import json
import subprocess
from dataclasses import dataclass
from functools import lru_cache
from importlib import metadata
from pathlib import Path
from typing import Callable, Optional

from cosim.config import PROJECT_ROOT
from cosim.plants import fmugen, modelica

FMU_SOURCES = PROJECT_ROOT / "fmus"
BUILD_DIR = FMU_SOURCES / "build"
STAMP = BUILD_DIR / ".stamp.json"

#: the shipped plant models: name -> Modelica file (model name = file stem)
SHIPPED = {
    "Unicycle": FMU_SOURCES / "Unicycle.mo",
    "DiffDriveRobot": FMU_SOURCES / "DiffDriveRobot.mo",
}
FMI_VERSIONS = (2, 3)


def fmu_path(model: str, fmi: int = 2, build_dir: Path = BUILD_DIR) -> Path:
    """Where the build puts ``model`` for FMI ``fmi``."""
    return build_dir / f"{model}.fmu" if fmi == 2 else build_dir / f"fmi{fmi}" / f"{model}.fmu"


@dataclass(frozen=True)
class Built:
    model: str
    fmi: int
    path: Path
    rebuilt: bool


def _packages() -> str:
    return ", ".join(f"{p}=={metadata.version(p)}" for p in ("rumoca", "casadi", "fmpy"))


@lru_cache(maxsize=1)
def _versions() -> str:
    """The toolchain: package versions and the first line of ``gcc --version``."""
    try:
        gcc = subprocess.run(["gcc", "--version"], capture_output=True, text=True, timeout=30).stdout
    except (OSError, subprocess.SubprocessError):
        gcc = ""
    return _packages() + "; " + (gcc.splitlines()[0] if gcc else "no gcc")


def digest(source: Path) -> str:
    """Digest of one model's build inputs."""
    h = hashlib.sha256(_versions().encode())
    here = Path(__file__).resolve().parent
    files = [source, *sorted(fmugen.TEMPLATES.glob("*")), here / "modelica.py", here / "fmugen.py"]
    for f in files:
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def _read_stamp(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def build_model(model: str, source: Path, build_dir: Path = BUILD_DIR,
                fmi_versions=FMI_VERSIONS, rtol: float = fmugen.RTOL_DEFAULT) -> list[Path]:
    """Lower ``source`` once and build + validate its FMU for each FMI version."""
    from fmpy.validation import validate_fmu

    m = modelica.lower(source, model)
    tool = f"dmpc-cosim fmugen ({_packages()})"
    out = []
    for fmi in fmi_versions:
        path = fmugen.build_fmu(m, fmi, fmu_path(model, fmi, build_dir), rtol=rtol, tool=tool)
        problems = validate_fmu(str(path))
        if problems:
            path.unlink()
            raise fmugen.FmuBuildError(f"{path.name} (FMI {fmi}) fails validation: " + "; ".join(problems))
        out.append(path)
    return out


def build_all(force: bool = False, build_dir: Path = BUILD_DIR,
              progress: Optional[Callable[[str], None]] = None) -> list[Built]:
    """Build every shipped model that is missing or stale; returns what exists afterwards."""
    stamp_path = build_dir / STAMP.name
    stamp = _read_stamp(stamp_path)
    done: list[Built] = []
    for model, source in SHIPPED.items():
        d = digest(source)
        paths = [fmu_path(model, fmi, build_dir) for fmi in FMI_VERSIONS]
        fresh = not force and stamp.get(model) == d and all(p.is_file() for p in paths)
        if not fresh:
            if progress:
                progress(model)
            paths = build_model(model, source, build_dir)
            stamp[model] = d
            build_dir.mkdir(parents=True, exist_ok=True)
            stamp_path.write_text(json.dumps(stamp, indent=2, sort_keys=True) + "\n")
        done += [Built(model, fmi, p, not fresh) for fmi, p in zip(FMI_VERSIONS, paths)]
    return done
