"""``dmpc report``: every finished experiment and sweep under results/ on one static page (docs/results.md).

:func:`gather` finds the results: an *experiment* is a directory holding
``meta.json`` and ``table.md`` (what every ``dmpc experiment`` writes); a *sweep*
is a directory under ``results/sweeps/`` holding ``table.csv`` (``dmpc sweep``); a
directory whose ``table.md`` was written by ``dmpc codec pick --md`` is a section too.
Unfinished outputs (``NAME.partial-XXXX``, ``NAME.old-XXXX``) are skipped. Each
becomes a :class:`Section`: its table, its figures (PNGs in the directory and one
level below, except ``models/``, the training curves of every per-length model),
a few facts from ``meta.json`` and, where the paper reports the quantity, the
paper's values beside the table (:data:`PAPER`). :func:`write_html` renders one
self-contained HTML page (inline style, no script, images by relative path) and
:func:`write_markdown` its Markdown twin.
"""

from __future__ import annotations

import html
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Optional

#: how every page dmpc writes begins; a file that begins so may be replaced without --force
MARK_HTML = '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><meta name="generator" content="dmpc report">'
MARK_MD = "<!-- written by dmpc report -->"

#: experiment directory -> (title, paper section)
TITLES = {
    "example": ("The paper's exemplary two-robot task", "section 5.1, figure of the exemplary task"),
    "final_cost": ("Final cost over random tasks", "section 5.1, table of final costs"),
    "terminal_cdf": ("Terminal deviation in y^R", "section 5.1, figure of the CDFs"),
    "horizon": ("Six-robot parallel parking: learned codes vs a shorter horizon", "section 5.2"),
    "network": ("Compression on a constrained network", "section 5.3, the embedded-hardware tables (p̄ = 3, 10)"),
    "embedded": ("Embedded hardware over Wi-Fi: the analytic 802.11 model", "section 5.3, tables 3 and 4"),
    "embedded_dds": ("Embedded hardware over Wi-Fi: real processes on dds, wall clock", "section 5.3, tables 3 and 4"),
    "embedded_20s": ("Embedded hardware over Wi-Fi: three backends side by side, T = 20 s",
                     "section 5.3, tables 3 and 4"),
    "wifi_validation": ("The analytic 802.11 model against ns-3", "beyond the paper (issue 9)"),
    "codec_table": ("Every codec and code length", "beyond the paper"),
    "codec_pick": ("The smallest codec that works (dmpc codec pick)", "beyond the paper"),
}
#: how every picks table of ``dmpc codec pick --md`` begins (it may replace a file that begins so without --force)
PICKS_MARK = "<!-- written by dmpc codec pick -->"


def _paper_final_cost() -> str:
    from cosim.experiments.batch import markdown_table
    from cosim.experiments.final_cost import PAPER as FC

    rows = [[label, *("< 1e-16" if v is None else f"{v:.4e}" for v in values)] for label, values in FC.items()]
    return ("200 random tasks, N = 2..6 (FC: full communication, RC: the plain autoencoder):\n\n"
            + markdown_table(["type", "average", "lowest", "highest"], rows))


def _paper_network() -> str:
    from cosim.experiments.batch import markdown_table

    # section 5.3's tables: p̄ = 3 (average of five experiments), p̄ = 10 (of two), Raspberry Pi 5s over Wi-Fi
    rows = [["FC (not waiting)", "98.67 / 199.87", "0 / 200.03"], ["FC (waiting)", "99.63 / 202.78", "99.65 / 453.07"],
            ["RC (not waiting)", "98.64 / 199.83", "96.67 / 199.91"], ["RC (waiting)", "99.78 / 201.48", "98.33 / 205.82"]]
    return ("Four robots parallel parking on embedded hardware over 2.4 GHz Wi-Fi, T = 200 s; "
            "received % / runtime in s:\n\n" + markdown_table(["type", "p̄ = 3", "p̄ = 10"], rows)
            + "\nAverage terminal deviation in y^R, RC not waiting, p̄ = 10: 9.53e-5 mm.\n")


#: experiment directory -> the paper's values, as Markdown (the paper's own words and numbers)
PAPER = {
    "example": lambda: ("Trajectories of FC and RC follow each other; towards the end FC's cost is several orders "
                        "of magnitude below RC's, and RC's accuracy is better than typical position measurements. "
                        "(The figure prints no values.)\n"),
    "final_cost": _paper_final_cost,
    "terminal_cdf": lambda: ("120 tasks, N = 2..4, T = 300 s: FC reaches a significantly lower deviation than RC; "
                             "RC stays far below 1 mm, reliably. (The figure prints no values.)\n"),
    "horizon": lambda: ("RC converges to a cost matching the idealised runs and reaches the set-point about as fast "
                        "as FC until its accuracy limit; H = 5 (same δt) needs significantly longer, H = 5 with "
                        "δt = 1 s is worse still. (The figures print no values.)\n"),
    "network": _paper_network,
}


@dataclass
class Section:
    """One result directory on the page."""

    kind: str  # experiment or sweep
    name: str
    path: Path
    title: str
    source: str  # the paper's section, or "beyond the paper"
    table_md: str
    figures: list[Path] = field(default_factory=list)
    facts: dict[str, Any] = field(default_factory=dict)
    paper_md: Optional[str] = None


def _unfinished(path: Path) -> bool:
    return ".partial-" in path.name or ".old-" in path.name


def _figures(directory: Path) -> list[Path]:
    top = sorted(directory.glob("*.png"))
    below = sorted(p for p in directory.glob("*/*.png") if p.parent.name != "models" and not _unfinished(p.parent))
    return top + below


def _facts(meta: dict) -> dict[str, Any]:
    """The scalar entries of meta.json worth a line on the page."""
    keep = {k: v for k, v in meta.items() if isinstance(v, (str, int, float, bool))}
    if isinstance(keep.get("wall_time_s"), float):
        keep["wall_time_s"] = f"{keep['wall_time_s']:.1f} s"
    return keep


def experiment_section(directory: Path) -> Section:
    """An experiment's directory (or a picks table's: it has no meta.json)."""
    meta_file = directory / "meta.json"
    meta = json.loads(meta_file.read_text()) if meta_file.is_file() else {}
    title, source = TITLES.get(directory.name, (directory.name.replace("_", " "), ""))
    paper = PAPER.get(directory.name)
    table = (directory / "table.md").read_text().removeprefix(PICKS_MARK + "\n")
    return Section("experiment", directory.name, directory, title, source, table,
                   _figures(directory), _facts(meta), paper() if paper else None)


def is_picks_table(path: Path) -> bool:
    """Whether ``path`` is a file that ``dmpc codec pick --md`` wrote (its first line is :data:`PICKS_MARK`)."""
    if not path.is_file():
        return False
    with path.open(errors="replace") as f:
        return f.readline().rstrip("\n") == PICKS_MARK


def sweep_section(directory: Path) -> Section:
    """A sweep: its grid as run (spec.yaml), how many runs succeeded, its plots."""
    import pandas as pd

    from cosim.experiments.batch import markdown_table

    table = pd.read_csv(directory / "table.csv")
    facts: dict[str, Any] = {"runs": len(table)}
    if "error" in table:
        facts["failed runs"] = int(table["error"].notna().sum())
    if "success" in table:
        facts["success (final position error ≤ 1 mm)"] = f"{100 * table['success'].astype(bool).mean():.1f} %"
    spec = (directory / "spec.yaml").read_text() if (directory / "spec.yaml").is_file() else ""
    shown = [c for c in table.columns if c in (*_axes(spec), "seed", "success", "final_cost", "received_fraction")]
    head = table[shown].head(12) if shown else table.iloc[:0]
    text = f"```yaml\n{spec}```\n\n" if spec else ""
    if len(head):
        text += (f"First {len(head)} of {len(table)} rows (full table: `table.csv`):\n\n"
                 + markdown_table(list(head.columns), head.astype(str).values.tolist()))
    return Section("sweep", directory.name, directory, f"Sweep {directory.name}", "", text, _figures(directory),
                   facts)


def _axes(spec: str) -> list[str]:
    """The swept keys of a sweep spec (its ``grid`` mapping), if it has one."""
    import yaml

    doc = yaml.safe_load(spec) if spec else None
    grid = doc.get("grid") if isinstance(doc, dict) else None
    return list(grid) if isinstance(grid, dict) else []


def gather(results: Path) -> tuple[list[Section], list[Path]]:
    """Every finished experiment and sweep under ``results`` (paper order first), and loose figures."""
    sweeps_dir = results / "sweeps"
    found = [p.parent for p in results.rglob("meta.json")
             if (p.parent / "table.md").is_file() and sweeps_dir not in p.parents
             and not any(_unfinished(q) for q in [p.parent, *p.parent.parents])]
    found += [p.parent for p in results.glob("*/table.md")
              if not (p.parent / "meta.json").exists() and not _unfinished(p.parent) and is_picks_table(p)]
    order = list(TITLES)
    found.sort(key=lambda d: (order.index(d.name) if d.name in order else len(order), str(d)))
    sections = [experiment_section(d) for d in found]
    if sweeps_dir.is_dir():
        sections += [sweep_section(d) for d in sorted(sweeps_dir.iterdir())
                     if d.is_dir() and not _unfinished(d) and (d / "table.csv").is_file()]
    return sections, sorted(results.glob("*.png"))


# -- rendering --------------------------------------------------------------------------------------
STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1200px; color: #222; padding: 0 1em; }
section { border-top: 1px solid #ccc; margin-top: 2em; padding-top: 0.5em; }
.pair { display: grid; grid-template-columns: minmax(0, 3fr) minmax(0, 1.4fr); gap: 1.5em; align-items: start; }
.paper { background: #f6f3e8; border-left: 4px solid #b59a3c; padding: 0.3em 1em; font-size: 0.92em; }
.facts { color: #555; font-size: 0.9em; }
table { border-collapse: collapse; font-size: 0.85em; margin: 0.5em 0; }
th, td { border: 1px solid #ccc; padding: 2px 6px; text-align: right; }
th:first-child, td:first-child { text-align: left; }
td { white-space: nowrap; }
.pair h2 { font-size: 1.1em; }
figure { display: inline-block; margin: 0.5em; max-width: 48%; vertical-align: top; }
figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 0.8em; color: #555; }
pre { background: #f4f4f4; padding: 0.5em; overflow-x: auto; }
nav li { margin: 0.1em 0; }
"""


def _md(text: str) -> str:
    from markdown_it import MarkdownIt

    return MarkdownIt("commonmark", {"html": False}).enable("table").render(text)


def _rel(path: Path, base: Path) -> str:
    return Path(os.path.relpath(path.resolve(), base.resolve())).as_posix()


def _facts_line(facts: dict[str, Any]) -> str:
    return "; ".join(f"{k}: {v}" for k, v in facts.items())


def _html_section(s: Section, base: Path) -> str:
    facts = html.escape(_facts_line(s.facts))
    where = html.escape(_rel(s.path, base))
    head = (f'<section id="{html.escape(s.kind)}-{html.escape(s.name)}"><h2>{html.escape(s.title)}</h2>'
            f'<p class="facts">{html.escape(s.source) + " · " if s.source else ""}<code>{where}/</code>'
            f'{" · " + facts if facts else ""}</p>')
    ours = f"<div><h3>Ours</h3>{_md(s.table_md)}</div>"
    paper = f'<aside class="paper"><h3>Paper</h3>{_md(s.paper_md)}</aside>' if s.paper_md else ""
    figs = "".join(f'<figure><img src="{html.escape(_rel(f, base))}" alt="{html.escape(f.name)}">'
                   f"<figcaption>{html.escape(_rel(f, s.path))}</figcaption></figure>" for f in s.figures)
    return head + f'<div class="pair">{ours}{paper}</div>' + (f"<div>{figs}</div>" if figs else "") + "</section>"


def write_html(out: Path, sections: list[Section], loose: list[Path], title: str) -> None:
    base = out.parent
    nav = "".join(f'<li><a href="#{s.kind}-{html.escape(s.name)}">{html.escape(s.title)}</a></li>' for s in sections)
    body = "".join(_html_section(s, base) for s in sections)
    if loose:
        figs = "".join(f'<figure><img src="{html.escape(_rel(f, base))}" alt="{html.escape(f.name)}">'
                       f"<figcaption>{html.escape(f.name)}</figcaption></figure>" for f in loose)
        body += f'<section id="figures"><h2>Other figures</h2><div>{figs}</div></section>'
    page = (f'{MARK_HTML}<title>{html.escape(title)}</title>'
            f'<link rel="icon" href="data:,"><style>{STYLE}</style></head><body><h1>{html.escape(title)}</h1>'
            f"<p>{len(sections)} results. Each table is ours; the box beside it quotes the paper where the paper "
            f"reports the quantity.</p><nav><ul>{nav}</ul></nav>{body}</body></html>\n")
    out.write_text(page)


def write_markdown(out: Path, sections: list[Section], loose: list[Path], title: str) -> None:
    base = out.parent
    parts = [f"{MARK_MD}\n# {title}\n\n{len(sections)} results; each table is ours, the paper's values follow it where the "
             "paper reports the quantity.\n"]
    for s in sections:
        facts = _facts_line(s.facts)
        parts.append(f"\n## {s.title}\n\n{s.source + ' · ' if s.source else ''}`{_rel(s.path, base)}/`"
                     f"{' · ' + facts if facts else ''}\n\n{s.table_md.rstrip()}\n")
        if s.paper_md:
            parts.append("\n**Paper:** " + s.paper_md.rstrip() + "\n")
        parts += [f"\n![{_rel(f, s.path)}]({_rel(f, base)})\n" for f in s.figures]
    if loose:
        parts.append("\n## Other figures\n")
        parts += [f"\n![{f.name}]({_rel(f, base)})\n" for f in loose]
    out.write_text("".join(parts))


def build(results: Path, out: Path, title: str = "dmpc-cosim results") -> list[Section]:
    """Write ``out`` (HTML) and its Markdown twin beside it; the sections they show."""
    sections, loose = gather(results)
    write_html(out, sections, loose, title)
    write_markdown(out.with_suffix(".md"), sections, loose, title)
    return sections
