"""``dmpc sweep``: runs over the Cartesian product of scenario keys, and their plots (docs/sweeps.md).

::

    dmpc sweep BASE.yaml --grid KEY=V1,V2,... [--grid ...] [--repeat R] [--out DIR] [--cluster C]
    dmpc sweep SPEC.yaml [--out DIR] [--cluster C]
    dmpc sweep plot DIR --x KEY [--y KEY] --metric FIELD
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

from dmpc.errors import InvalidInput


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sweep", help="run a grid of scenarios into one table (or: sweep plot DIR)",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("target", metavar="BASE|SPEC|plot",
                   help="a sweep spec (a file, or a name in configs/sweeps/), a scenario file or shipped name "
                        "(with --grid), or 'plot'")
    p.add_argument("dir", nargs="?", type=Path, help="plot: the sweep directory")
    run = p.add_argument_group("running a sweep")
    run.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2,...",
                     help="an axis: a dotted scenario key and its values (YAML; repeatable); on a spec it adds "
                          "an axis or replaces the spec's axis of that key")
    run.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                     help="override a field of every run (repeatable)")
    run.add_argument("--repeat", type=int, default=None, help="runs per grid point, seeds drawn from the base seed")
    run.add_argument("--out", type=Path, help="sweep directory (default results/sweeps/NAME); reruns resume it")
    run.add_argument("--workers", type=int, default=2, help="local worker processes (default 2)")
    run.add_argument("--cluster", help="local:K (Dask LocalCluster on 127.0.0.1) or tcp://HOST:PORT (a scheduler)")
    plot = p.add_argument_group("plotting a sweep (dmpc sweep plot DIR ...)")
    plot.add_argument("--x", help="grid key on the x axis")
    plot.add_argument("--y", help="second grid key: a heatmap")
    plot.add_argument("--metric", help="table column to show, e.g. final_cost, received_fraction, success")
    plot.add_argument("--png", type=Path, help="figure file (default DIR/METRIC_by_X[_Y].png)")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    if args.target == "plot":
        return _plot(args)
    if args.dir is not None or args.x or args.y or args.metric or args.png:
        raise InvalidInput("dmpc sweep: DIR, --x, --y, --metric and --png belong to `dmpc sweep plot DIR`")
    from cosim.sweeps.run import run_sweep
    from cosim.sweeps.spec import points

    spec, base = sweep_spec(args.target, args.grid, args.overrides, args.repeat)
    pts = points(spec, base)
    res = run_sweep(spec, pts, args.out or Path("results") / "sweeps" / spec.name, args.workers, args.cluster)
    errors = res.table["error"].notna().sum() if "error" in res.table else 0
    print(f"sweep {spec.name}: {len(pts)} runs ({res.ran} run now, {res.cached} cached), {errors} with an error; "
          f"table: {res.out / 'table.parquet'}")
    return 0 if errors == 0 else 1


def sweep_spec(target: str, grid: list[str], overrides: list[str], repeat: int | None):
    """The spec ``dmpc sweep TARGET`` means (a spec file, or a base scenario and --grid) and its base file."""
    from cosim.config import scenario_file
    from cosim.sweeps.spec import SweepSpec, load_spec, parse_grid, spec_file

    path = spec_file(target)
    if path is not None:
        spec, base = load_spec(path)
        update = {"grid": {**spec.grid, **parse_grid(grid)}, "set": spec.overrides + overrides}  # --grid replaces
        return spec.model_copy(update=update | ({"repeat": repeat} if repeat else {})), base
    if not grid:
        raise InvalidInput(f"dmpc sweep {target}: a base scenario needs at least one --grid KEY=V1,V2,...")
    if repeat is not None and repeat < 1:
        raise InvalidInput(f"--repeat {repeat}: expected at least 1")
    base = scenario_file(target)
    name = re.sub(r"[^A-Za-z0-9_.-]", "_", base.stem)
    return SweepSpec(name=name, base=str(base), set=overrides, grid=parse_grid(grid), repeat=repeat or 1), base


def _plot(args: argparse.Namespace) -> int:
    from cosim.sweeps.plot import plot_sweep

    if args.dir is None or not args.x or not args.metric:
        raise InvalidInput("dmpc sweep plot: expected DIR --x KEY --metric FIELD (and optionally --y KEY)")
    path = plot_sweep(args.dir, args.x, args.y, args.metric, args.png)
    print(f"figure: {path}")
    return 0
