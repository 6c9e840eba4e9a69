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
import importlib.machinery
import importlib.util
import os
import sys
import traceback
from collections.abc import Sequence
from typing import Any

#: (name, help, module, kind): kind "group" -> ``add_cli(subparsers)``, "command" -> ``configure(parser)``.
ENTRIES: tuple[tuple[str, str, str, str], ...] = (
    ("demo", "the main job: build a small dataset, run baselines, write a report", "lingonav.demo", "command"),
    ("world", "generate and inspect procedural worlds", "lingonav.world.cli", "group"),
    ("sim", "watch an agent in the simulator", "lingonav.play", "group"),
    ("dataset", "generate episode datasets", "lingonav.datasets.cli", "group"),
    ("data", "validate and convert dataset files in the real formats", "lingonav.datasets.formats.cli", "group"),
    ("evaluate", "run an agent on a dataset split and report metrics", "lingonav.evaluation.evaluate_cli", "command"),
    ("eval", "evaluate result files in the official formats (R2R, ...)", "lingonav.evaluation.cli", "group"),
    ("train", "train a PointNav agent (PPO, behaviour cloning) on a dataset, resumably", "lingonav.training.cli", "group"),
    ("bench", "train and evaluate the baselines of a task family", "lingonav.bench.cli", "group"),
    ("report", "write an HTML report of one or more runs", "lingonav.report.cli", "command"),
)


def _available(module: str) -> bool:
    """Whether ``module`` is installed, found without importing it or its parent packages.

    ``importlib.util.find_spec("a.b.c")`` would import ``a.b`` to search it, and a package's
    ``__init__`` may be heavy (``lingonav.report`` loads the plotting stack): every command
    would pay for it on every run. The parents' directories are searched instead.
    """
    top, *rest = module.split(".")
    try:
        spec = importlib.util.find_spec(top)
    except (ImportError, ValueError):
        return False
    name = top
    for part in rest:
        if spec is None or not spec.submodule_search_locations:
            return False
        name = f"{name}.{part}"
        spec = importlib.machinery.PathFinder.find_spec(name, list(spec.submodule_search_locations))
    return spec is not None


def build_parser(argv: Sequence[str] = ()) -> argparse.ArgumentParser:
    """The argument parser; only the entry named by ``argv[0]`` is fully configured."""
    from lingonav import __version__

    parser = argparse.ArgumentParser(
        prog="lingonav",
        description="lingonav: language-guided embodied navigation on procedural and real worlds.",
        epilog=EPILOG,
    )
    parser.add_argument("--version", action="version", version=f"lingonav {__version__}")
    parser.add_argument("--debug", action="store_true", help="show the traceback of an error (anywhere on the line)")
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
    from lingonav.argtypes import apply_policy

    apply_policy(parser)  # the shared ranges of --seed, --houses, --workers, ... for every command
    return parser


#: Exit status of each kind of failure (documented in ``lingonav --help``).
EXIT_USAGE = 2  # bad arguments or input: argparse, OptionError, FormatError, any LingonavError
EXIT_OS = 1  # the operating system refused (file not found, permission, disk full, ...)
EXIT_INTERRUPTED = 130  # Ctrl-C (128 + SIGINT, the shell convention)
EXIT_BUG = 70  # an unexpected exception: a bug in lingonav (EX_SOFTWARE)

EPILOG = (
    "exit status: 0 done; 2 bad arguments or input (the message names the option, or the file, record and field); "
    "1 an operating-system error (file not found, permission, disk full); 130 interrupted; 70 an unexpected error "
    "(a bug: please report it with the --debug traceback). --debug (anywhere on the line, or LINGONAV_DEBUG=1) "
    "shows the traceback of any error."
)


def _split_debug(args: list[str]) -> tuple[list[str], bool]:
    """Remove ``--debug`` from anywhere before a ``--`` (it is a global flag); True if it was there."""
    end = args.index("--") if "--" in args else len(args)
    head = [a for a in args[:end] if a != "--debug"]
    return head + args[end:], len(head) != end or os.environ.get("LINGONAV_DEBUG", "") not in ("", "0")


def describe_os_error(e: OSError) -> str:
    """One line for an :class:`OSError`: what the system said and the file(s) it was about."""
    what = e.strerror or str(e) or type(e).__name__
    files = [str(f) for f in (e.filename, e.filename2) if f is not None]
    return f"{what}: {' -> '.join(files)}" if files else what


def _command_parser(parser: argparse.ArgumentParser, args: argparse.Namespace) -> argparse.ArgumentParser:
    """The (sub)parser of the command that ran (``lingonav dataset generate``), for its usage line."""
    p = parser
    for dest in ("entry", "command"):
        name = getattr(args, dest, None)
        subs = [a for a in p._actions if isinstance(a, argparse._SubParsersAction)]
        if name is None or not subs or name not in subs[0].choices:
            break
        p = subs[0].choices[name]
    return p


def _option_message(parser: argparse.ArgumentParser, args: argparse.Namespace, e: Any) -> str:
    """An :class:`~lingonav.errors.OptionError` the way argparse words its own errors."""
    p = _command_parser(parser, args)
    what = f"argument {e.option}" if str(e.option).startswith("-") else f"option {e.option!r}"
    return f"{p.format_usage().rstrip()}\n{p.prog}: error: {what}: {e.message}"


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``lingonav`` console script; returns the exit status.

    No traceback reaches the user: every error becomes one line on stderr
    (``lingonav: error: ...``) and an exit status (:data:`EPILOG`); ``--debug`` shows the
    traceback as well.
    """
    args_list, debug = _split_debug(list(sys.argv[1:] if argv is None else argv))
    parser = build_parser(args_list)
    try:
        # A command whose options another parser reads (``train``: tyro) sets ``passthrough``
        # and gets the rest of the line in ``args.passthrough_args``; for the others an unknown
        # option is argparse's usual error.
        args, extra = parser.parse_known_args(args_list)
        if extra and not getattr(args, "passthrough", False):
            args = parser.parse_args(args_list)
        args.passthrough_args = extra
    except SystemExit as e:  # argparse's own errors (status 2), --help and --version (0)
        return e.code if isinstance(e.code, int) else (0 if e.code is None else EXIT_USAGE)
    if not hasattr(args, "func"):
        parser.print_help()
        return EXIT_USAGE
    from lingonav.errors import LingonavError, OptionError

    try:
        result = args.func(args)
    except KeyboardInterrupt:
        if debug:
            traceback.print_exc()
        print("lingonav: interrupted (what was finished is kept; rerun the same command to resume)", file=sys.stderr)
        return EXIT_INTERRUPTED
    except OptionError as e:
        if debug:
            traceback.print_exc()
        print(_option_message(parser, args, e), file=sys.stderr)
        return EXIT_USAGE
    except LingonavError as e:
        if debug:
            traceback.print_exc()
        print(f"lingonav: error: {e}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as e:
        if debug:
            traceback.print_exc()
        print(f"lingonav: error: {describe_os_error(e)}", file=sys.stderr)
        return EXIT_OS
    except Exception as e:  # noqa: BLE001 - a bug: still one line (with --debug, the traceback)
        if debug:
            traceback.print_exc()
        first = (str(e).splitlines() or [""])[0][:300]
        print(f"lingonav: error: unexpected {type(e).__name__}: {first} (this is a bug in lingonav; "
              "rerun with --debug for the traceback and report it)", file=sys.stderr)
        return EXIT_BUG
    return int(result or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
