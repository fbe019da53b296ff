"""``dmpc report``: one HTML page (and its Markdown twin) of every finished result under results/ (docs/results.md)."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("report", help="gather every experiment and sweep under results/ into one HTML page")
    p.add_argument("--results", type=Path, default=Path("results"), help="the results directory (default results)")
    p.add_argument("--out", type=Path, default=None,
                   help="the HTML file (default RESULTS/report.html); the Markdown twin goes beside it (.md)")
    p.add_argument("--force", action="store_true", help="overwrite files that an earlier dmpc report did not write")
    p.set_defaults(func=main)


def _ours(path: Path) -> bool:
    """Whether ``path`` is a page an earlier ``dmpc report`` wrote."""
    from cosim.report import MARK_HTML, MARK_MD

    try:
        head = path.read_text(errors="replace")[:200]
    except OSError:
        return False
    return head.startswith(MARK_HTML) or head.startswith(MARK_MD)


def main(args: argparse.Namespace) -> int:
    from cosim.outputs import check_file
    from cosim.report import build
    from dmpc.errors import InputFileError

    if not args.results.is_dir():
        raise InputFileError(f"--results {str(args.results)!r} is not a directory")
    out = args.out if args.out is not None else args.results / "report.html"
    if out.suffix != ".html":
        raise InputFileError(f"--out {str(out)!r}: expected a file name ending in .html")
    for path in (out, out.with_suffix(".md")):
        check_file(path, args.force or _ours(path))
    sections = build(args.results, out)
    print(f"{len(sections)} results on {out} and {out.with_suffix('.md')}")
    return 0
