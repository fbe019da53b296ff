"""The build step behind ``make fmus`` / ``dmpc fmu build``: shipped Modelica models -> built FMUs.

Each model is built for FMI 2.0 (``<build>/<Model>.fmu``) and FMI 3.0
(``<build>/fmi3/<Model>.fmu``; ``<build>`` is :func:`fmus.build_dir`), validated with
``fmpy.validation.validate_fmu`` (a build with any problem fails), and recorded in
``<build>/.stamp.json`` with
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

from fmus import FMI_VERSIONS, SHIPPED, codegen, fmu_path, modelica
from fmus import build_dir as default_build_dir

STAMP = ".stamp.json"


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
    files = [source, *sorted(codegen.TEMPLATES.glob("*")), here / "modelica.py", here / "codegen.py"]
    for f in files:
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()


def _read_stamp(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


def build_model(model: str, source: Path, build_dir: Optional[Path] = None,
                fmi_versions=FMI_VERSIONS, rtol: float = codegen.RTOL_DEFAULT) -> list[Path]:
    """Lower ``source`` once and build + validate its FMU for each FMI version."""
    from fmpy.validation import validate_fmu

    build_dir = default_build_dir() if build_dir is None else Path(build_dir)
    m = modelica.lower(source, model)
    tool = f"dmpc-cosim fmus.codegen ({_packages()})"
    out = []
    for fmi in fmi_versions:
        path = codegen.build_fmu(m, fmi, fmu_path(model, fmi, build_dir), rtol=rtol, tool=tool)
        problems = validate_fmu(str(path))
        if problems:
            path.unlink()
            raise codegen.FmuBuildError(f"{path.name} (FMI {fmi}) fails validation: " + "; ".join(problems))
        out.append(path)
    return out


def build_all(force: bool = False, build_dir: Optional[Path] = None,
              progress: Optional[Callable[[str], None]] = None) -> list[Built]:
    """Build every shipped model that is missing or stale; returns what exists afterwards."""
    build_dir = default_build_dir() if build_dir is None else Path(build_dir)
    stamp_path = build_dir / STAMP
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
