"""``lingonav report RUN_DIR [RUN_DIR ...]``: write (and optionally serve) the HTML report of runs."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from lingonav.errors import OptionError


def _details(text: str) -> int | None:
    if text == "all":
        return None
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number or 'all', got {text!r}") from None
    if n < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {n}")
    return n


def default_out(run_dirs: list[str]) -> Path:
    """``RUN_DIR/report.html`` for one run; ``report.html`` here for a comparison."""
    return Path(run_dirs[0]) / "report.html" if len(run_dirs) == 1 else Path("report.html")


def _run(args: argparse.Namespace) -> int:
    from rich.progress import Progress

    from lingonav.report.build import Report, ReportOptions
    from lingonav.report.details import FrameOptions
    from lingonav.ui import console

    if args.frames < 0:
        raise OptionError("--frames", f"must be >= 0, got {args.frames}")
    if args.page_size < 1:
        raise OptionError("--page-size", f"must be >= 1, got {args.page_size}")
    opts = ReportOptions(details=args.details, frames=FrameOptions(max_frames=args.frames), page_size=args.page_size,
                         data=args.data, seed=args.seed)
    from lingonav.evaluation.runner import cut_off_tail

    from lingonav.datasets.validate import check_run_dir

    c = console()
    for d in args.run_dirs:
        if not Path(d).is_dir():
            raise OptionError("RUN_DIR", f"{d} is not a directory (expected the --out folder of `lingonav evaluate`)")
        check_run_dir(d, counts=False)  # metrics.json, settings.json and the log's records, before any work
        cut = cut_off_tail(Path(d) / "trajectories.jsonl")
        if cut:
            c.print(f"[yellow]{d}: the last line of trajectories.jsonl ({cut} bytes) was cut off by an interrupted run; "
                    "the report leaves that episode out (rerun `lingonav evaluate` with this --out to repair and finish "
                    "it)[/yellow]")
    t0 = time.perf_counter()
    rep = Report(args.run_dirs, opts)
    out = Path(args.out) if args.out else default_out(args.run_dirs)
    n_pre = rep.n_episodes if args.details is None else min(args.details, rep.n_episodes)
    with Progress(transient=True) as progress:
        bar = progress.add_task("rendering episode details", total=n_pre)
        rep.write(out, progress=lambda n: progress.advance(bar, n))
    c.print(f"wrote {out} ({rep.n_episodes} episodes, {n_pre} with maps and frames, assets in {rep.assets}) "
            f"in {time.perf_counter() - t0:.1f} s")
    if args.serve:
        from lingonav.report.serve import serve

        serve(rep, out, args.port)
    return 0


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("run_dirs", nargs="+", metavar="RUN_DIR", help="run directories of `lingonav evaluate`; several are compared")
    from lingonav.argtypes import output_file_of

    p.add_argument("--out", type=output_file_of(".html", ".htm"),
                   help="the HTML file (default RUN_DIR/report.html, or ./report.html for several runs); "
                   "assets go to a sibling <name>_assets/ folder")
    p.add_argument("--data", help="dataset directory (default: the runs' metrics.json meta.data)")
    p.add_argument("--details", type=_details, default=100,
                   help="episodes whose map and frames are pre-rendered, in the browser's default order, or 'all' (default 100)")
    p.add_argument("--frames", type=int, default=16, help="egocentric frames per episode and run, evenly spaced; 0 for none (default 16)")
    p.add_argument("--page-size", type=int, default=50, help="episodes per page of the browser (default 50)")
    p.add_argument("--seed", type=int, default=0, help="seed of the bootstrap intervals the report computes")
    p.add_argument("--serve", action="store_true", help="serve the report on localhost and render other episodes on demand")
    p.add_argument("--port", type=int, default=8000, help="port for --serve (default 8000; 0 picks a free one)")
    p.set_defaults(func=_run)
