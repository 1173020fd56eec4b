"""``figure fig1|fig2|fig3``: the paper's figures, in its layout."""
from __future__ import annotations

from ..viz import paper
from .common import UsageError


def cmd_figure(args) -> int:
    times = None
    if args.times:
        try:
            times = [float(t) for t in args.times.split(",")]
        except ValueError:
            raise UsageError(f"--times must be comma-separated numbers, got {args.times!r}") from None
    fig = paper.figure(args.name, args.out, run=args.run, times=times, quick=args.quick, overwrite=args.force)
    for key, value in fig.numbers.items():
        print(f"  {key}: {shown(value)}")
    print(f"  written: {fig.path}")
    return 0


def shown(value) -> str:
    """A figure's number for a reader: 4 digits; beside a value the paper gives (``NAME_paper``),
    the paper's and the relative difference."""
    if not isinstance(value, dict):
        return f"{value:.4g}" if isinstance(value, float) else str(value)
    parts = []
    for k, v in value.items():
        if k.endswith("_paper"):
            continue
        parts.append(f"{k} = {v:.4g}" if isinstance(v, float) else f"{k} = {v}")
        paper = value.get(f"{k}_paper")
        if isinstance(paper, (int, float)) and paper:
            parts[-1] += f" (the paper: {paper:g}, {v / paper - 1:+.1%})"
    return ", ".join(parts)


def register(sub, finite) -> None:
    fg = sub.add_parser("figure", help="the paper's Fig. 1, 2 or 3 as a PNG, PDF or SVG")
    fg.add_argument("name", choices=("fig1", "fig2", "fig3"))
    fg.add_argument("--out", required=True, help="the file: .png, .pdf or .svg")
    fg.add_argument("--run", default=None, help="fig3: the run directory whose frames it draws")
    fg.add_argument("--times", default="", help="fig3: comma-separated times (default 170,300,500)")
    fg.add_argument("--quick", action="store_true", help="fig1, fig2: coarse lines, fewer points (under a minute)")
    fg.add_argument("--force", action="store_true", help="replace an existing file")
    fg.set_defaults(func=cmd_figure)
