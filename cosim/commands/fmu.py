"""``dmpc fmu build`` and ``dmpc fmu check PATH``: the plant FMUs.

``build`` turns the shipped Modelica models (fmus/*.mo) into FMI 2.0 and 3.0
Co-Simulation FMUs under fmus/build/, only where a source changed (``--force``:
all). ``check`` prints an FMU's variables and whether it fits the plant interface
(the scenario ``plant`` mapping: the default names, or those of ``--scenario``);
exit code 0 when it fits, 1 when it does not, 2 when the file cannot be read.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("fmu", help="build the plant FMUs, or check an FMU against the plant interface")
    fsub = p.add_subparsers(dest="fmu_command", required=True, metavar="ACTION")
    b = fsub.add_parser("build", help="build fmus/*.mo into fmus/build/ (FMI 2.0 and 3.0), when stale")
    b.add_argument("--force", action="store_true", help="rebuild even when up to date")
    b.add_argument("--out", type=Path, help="build directory (default: fmus/build in a source checkout, "
                                            "else $DMPC_FMU_DIR or ~/.cache/dmpc-cosim/fmus)")
    b.set_defaults(func=build_main)
    c = fsub.add_parser("check", help="print an FMU's variables and whether it fits the plant interface")
    c.add_argument("path", help="the .fmu file, or a shipped plant's build name (Unicycle.fmu, fmi3/Unicycle.fmu, ...)")
    c.add_argument("--scenario", help="take the variable mapping from this scenario's plant section")
    c.set_defaults(func=check_main)


def build_main(args: argparse.Namespace) -> int:
    from rich.console import Console

    from fmus.builder import build_all

    console = Console(stderr=True)
    with console.status("building FMUs") as status:
        built = build_all(force=args.force, build_dir=args.out,
                          progress=lambda m: status.update(f"building {m} (FMI 2.0 and 3.0)"))
    for b in built:
        what = "built     " if b.rebuilt else "up to date"
        print(f"{what}  FMI {b.fmi}.0  {_rel(b.path)}")
    return 0


def _rel(p: Path) -> str:
    try:
        return str(p.resolve().relative_to(Path.cwd()))
    except ValueError:
        return str(p)


def check_main(args: argparse.Namespace) -> int:
    from pydantic import ValidationError
    from rich.console import Console
    from rich.table import Table

    from cosim.config import ConfigError, fmu_path, format_validation_error, load_scenario
    from cosim.plants.fmu import fit_problems, read_description
    from cosim.plants.settings import FmuPlantSettings

    try:
        settings = FmuPlantSettings(fmu=str(fmu_path(args.path)))
    except ValidationError as err:
        raise ConfigError(f"{args.path}: {format_validation_error(err)}") from None
    if args.scenario:
        plant = load_scenario(args.scenario).plant
        if not isinstance(plant, FmuPlantSettings):
            raise ConfigError(f"--scenario {args.scenario}: its plant is not an FMU")
        settings = plant.model_copy(update={"fmu": settings.fmu})
    md = read_description(settings)
    path = Path(settings.fmu)
    kind = "Co-Simulation" if md.coSimulation else "Model Exchange only"
    table = Table(title=f"{path}: {md.modelName}, FMI {md.fmiVersion}, {kind}", title_justify="left")
    for col in ("vr", "name", "causality", "variability", "type", "start", "unit", "description"):
        table.add_column(col, overflow="fold", justify="right" if col == "vr" else "left")
    for v in md.modelVariables:
        table.add_row(str(v.valueReference), v.name, v.causality or "", v.variability or "", v.type,
                      "" if v.start is None else str(v.start), v.unit or "", v.description or "")
    console = Console(width=None if sys.stdout.isatty() else 160)  # pipes: no 80-column wrap
    console.print(table)
    problems = fit_problems(md, settings, path)
    if problems:
        console.print("[bold red]does not fit the plant interface:[/]")
        for p in problems:
            console.print(f"  - {p}", markup=False)
        return 1
    s = settings
    console.print("[bold green]fits the plant interface[/]: "
                  f"inputs v={s.inputs.v}, omega={s.inputs.omega}; "
                  f"outputs x={s.outputs.x}, y={s.outputs.y}, theta={s.outputs.theta}; "
                  f"initial pose x={s.initial_pose.x}, y={s.initial_pose.y}, theta={s.initial_pose.theta}"
                  + (f"; parameters {', '.join(s.parameters)}" if s.parameters else ""))
    return 0
