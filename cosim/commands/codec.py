"""``dmpc codec pick``: the smallest message whose runs all meet a target final cost (docs/sweeps.md).

::

    dmpc codec pick --network PROFILE[,PROFILE...] --policy P --target COST [--sweep DIR] [--md FILE]

With ``--sweep`` it reads that sweep's table; without, it runs the shipped
``codec_pick`` spec (configs/sweeps/codec_pick.yaml) on the named profiles and
policy (cached like every sweep, under ``--out``) and picks from it.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from dmpc.errors import InvalidInput


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("codec", help="choose a codec: the smallest message that meets a target (codec pick)")
    csub = p.add_subparsers(dest="codec_command", required=True, metavar="ACTION")
    pick = csub.add_parser("pick", help="the smallest message whose runs all meet --target under a network")
    pick.add_argument("--network", required=True, help="network profile(s), comma-separated")
    pick.add_argument("--policy", required=True, choices=("wait", "no-wait"))
    pick.add_argument("--target", required=True, type=_targets, help="largest acceptable final cost J "
                                                                     "(comma-separated: one pick per target)")
    pick.add_argument("--sweep", type=Path, help="a sweep directory to read (default: run a small one)")
    pick.add_argument("--out", type=Path, default=Path("results") / "sweeps" / "codec_pick_run",
                      help="without --sweep: where the small sweep goes (resumed if there)")
    pick.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                      help="without --sweep: override a field of every run (repeatable)")
    pick.add_argument("--workers", type=int, default=2)
    pick.add_argument("--cluster", help="local:K or tcp://HOST:PORT (see dmpc sweep)")
    pick.add_argument("--md", type=Path, help="also write the picks as a Markdown table to this file "
                                              "(an earlier one of codec pick is replaced; any other file needs --force)")
    pick.add_argument("--force", action="store_true", help="overwrite --md even if codec pick did not write it")
    pick.set_defaults(func=main)


def _targets(text: str) -> list[float]:
    try:
        values = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected final costs like 1e-8 or 1e-8,1e-12, got {text!r}") from None
    if not values or any(not v > 0 for v in values):
        raise argparse.ArgumentTypeError(f"expected positive final costs, got {text!r}")
    return values


def _profile_name(profile: str) -> str:
    from cosim.config import network_mapping

    return network_mapping(profile).get("name", "ideal")


def _small_sweep(args: argparse.Namespace, profiles: list[str]):
    from cosim.sweeps.run import run_sweep
    from cosim.sweeps.spec import load_spec, points, spec_file

    spec, base = load_spec(spec_file("codec_pick"))
    grid = {**spec.grid, "network": profiles}
    spec = spec.model_copy(update={"grid": grid, "set": spec.overrides + [f"policy.name={args.policy}"]
                                   + args.overrides})
    return run_sweep(spec, points(spec, base), args.out, args.workers, args.cluster).table


def main(args: argparse.Namespace) -> int:
    from cosim.sweeps.pick import describe, pick
    from cosim.sweeps.plot import read_sweep

    profiles = [p.strip() for p in args.network.split(",") if p.strip()]
    if not profiles:
        raise InvalidInput(f"--network {args.network!r}: name at least one profile")
    table = read_sweep(args.sweep)[0] if args.sweep else _small_sweep(args, profiles)
    lines = []
    for profile in profiles:
        for target in args.target:
            choice, cands = pick(table, _profile_name(profile), args.policy, target)
            print(f"\n{profile}, {args.policy}, final cost <= {target:g}: {describe(choice)}")
            print(cands.to_string(index=False, columns=[c for c in ("label", "bytes", "runs", "passed",
                                                                     "worst_final_cost") if c in cands]))
            worst = "—" if choice is None else f"{choice['worst_final_cost']:.2e}"
            lines.append(f"| {profile} | {args.policy} | {target:g} | {describe(choice)} | {worst} | "
                         f"{int(cands['meets_target'].sum())} of {len(cands)} |")
    if args.md:
        from cosim.outputs import check_file
        from cosim.report import PICKS_MARK, is_picks_table

        ours = is_picks_table(Path(args.md).expanduser())
        path = check_file(args.md, force=args.force or ours, what="--md")
        source = args.sweep or args.out
        head = (f"Picks of `dmpc codec pick` from the sweep `{source}` ({len(table)} runs): the smallest message "
                "all of whose runs under the network and policy end at final J <= target.\n\n"
                "| network | policy | target J | smallest message | its worst final J | messages meeting it |\n"
                "|---|---|---|---|---|---|\n")
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(PICKS_MARK + "\n" + head + "\n".join(lines) + "\n")
        print(f"\npicks: {path}")
    return 0
