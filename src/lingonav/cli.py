"""The ``lingonav`` command.

Each command group lives beside the code it drives and registers itself through an
``add_cli(subparsers)`` function; this module only assembles them, importing each group
lazily so that ``lingonav --help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

#: Command groups: (name, help, module providing ``add_cli(subparsers)`` for its subcommands).
GROUPS: tuple[tuple[str, str, str], ...] = (
    ("world", "generate and inspect procedural worlds", "lingonav.world.cli"),
    ("dataset", "generate episode datasets", "lingonav.datasets.cli"),
    ("eval", "evaluate result files in the official formats (R2R, ...)", "lingonav.evaluation.cli"),
)

#: Single commands: (name, help, module providing ``configure(parser)``).
COMMANDS: tuple[tuple[str, str, str], ...] = (
    ("evaluate", "run an agent on a dataset split and report metrics", "lingonav.evaluation.evaluate_cli"),
    ("demo", "the main job: build a small dataset, run baselines, write a report", "lingonav.demo"),
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="lingonav",
        description="lingonav: language-guided embodied navigation on procedural and real worlds.",
    )
    from lingonav import __version__

    parser.add_argument("--version", action="version", version=f"lingonav {__version__}")
    groups = parser.add_subparsers(dest="group", metavar="COMMAND")
    for name, help_text, module in GROUPS:
        sub = groups.add_parser(name, help=help_text, description=help_text)
        commands = sub.add_subparsers(dest="command", metavar="SUBCOMMAND")
        importlib.import_module(module).add_cli(commands)
        sub.set_defaults(func=lambda args, _sub=sub: _sub.print_help() or 2)
    for name, help_text, module in COMMANDS:
        cmd = groups.add_parser(name, help=help_text, description=help_text)
        importlib.import_module(module).configure(cmd)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``lingonav`` console script; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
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
