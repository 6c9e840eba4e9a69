"""The ``lingonav`` command.

Each command lives beside the code it drives. A *group* module provides
``add_cli(subparsers)`` for its subcommands (``lingonav world generate``); a *command*
module provides ``configure(parser)`` (``lingonav evaluate``). Only the module of the
command being run is imported, so ``lingonav --help`` stays fast and one command's heavy
dependencies (PyTorch, a browser driver) never slow down another.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys
from collections.abc import Sequence

#: (name, help, module, kind): kind "group" -> ``add_cli(subparsers)``, "command" -> ``configure(parser)``.
ENTRIES: tuple[tuple[str, str, str, str], ...] = (
    ("demo", "the main job: build a small dataset, run baselines, write a report", "lingonav.demo", "command"),
    ("world", "generate and inspect procedural worlds", "lingonav.world.cli", "group"),
    ("sim", "watch an agent in the simulator", "lingonav.sim.cli", "group"),
    ("dataset", "generate episode datasets", "lingonav.datasets.cli", "group"),
    ("data", "validate and convert dataset files in the real formats", "lingonav.datasets.formats.cli", "group"),
    ("evaluate", "run an agent on a dataset split and report metrics", "lingonav.evaluation.evaluate_cli", "command"),
    ("eval", "evaluate result files in the official formats (R2R, ...)", "lingonav.evaluation.cli", "group"),
    ("bench", "train and evaluate the baselines of a task family", "lingonav.bench.cli", "group"),
    ("report", "write an HTML report of one or more runs", "lingonav.report.cli", "command"),
)


def _available(module: str) -> bool:
    try:
        return importlib.util.find_spec(module) is not None
    except ModuleNotFoundError:
        return False


def build_parser(argv: Sequence[str] = ()) -> argparse.ArgumentParser:
    """The argument parser; only the entry named by ``argv[0]`` is fully configured."""
    from lingonav import __version__

    parser = argparse.ArgumentParser(
        prog="lingonav",
        description="lingonav: language-guided embodied navigation on procedural and real worlds.",
    )
    parser.add_argument("--version", action="version", version=f"lingonav {__version__}")
    sub = parser.add_subparsers(dest="entry", metavar="COMMAND")
    wanted = argv[0] if argv else None
    for name, help_text, module, kind in ENTRIES:
        if not _available(module):
            continue
        p = sub.add_parser(name, help=help_text, description=help_text)
        if name != wanted:
            continue
        mod = importlib.import_module(module)
        if kind == "group":
            commands = p.add_subparsers(dest="command", metavar="SUBCOMMAND")
            mod.add_cli(commands)
            p.set_defaults(func=lambda _args, _p=p: _p.print_help() or 2)
        else:
            mod.configure(p)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``lingonav`` console script; returns the exit status."""
    args_list = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(args_list)
    args = parser.parse_args(args_list)
    if not hasattr(args, "func"):
        parser.print_help()
        return 2
    from lingonav.errors import LingonavError

    try:
        result = args.func(args)
    except LingonavError as e:
        print(f"lingonav: error: {e}", file=sys.stderr)
        return 1
    return int(result or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
