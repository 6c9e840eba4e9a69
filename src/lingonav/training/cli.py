"""``lingonav train ppo|bc``: train a PointNav agent on a lingonav dataset, resumably.

The options are generated (by `tyro <https://brentyi.github.io/tyro/>`_) from the dataclasses
below and the trainers' configs they hold (:class:`~lingonav.training.ppo.PPOConfig`,
:class:`~lingonav.training.bc.BCConfig`): every field is a flag (nested ones by their path,
``--policy.inputs.sensors rgb depth``) with the field's documentation as its help, so the
command line and the Python API never drift apart. Each run writes ``log.csv`` and a
self-describing ``checkpoint.pt`` under ``--out`` (``lingonav evaluate --agent
OUT/checkpoint.pt`` runs it); ``--resume`` continues an interrupted run; ``--tensorboard DIR``
logs every number of ``log.csv`` to TensorBoard as well.

    lingonav dataset generate --task pointnav --houses 10 --out data/pn
    lingonav train ppo --data data/pn --out runs/ppo --total-steps 200000 --device auto
    lingonav train ppo --data data/pn --out runs/ppo --total-steps 200000 --resume   # after a crash
    lingonav evaluate --data data/pn --task pointnav --agent runs/ppo/checkpoint.pt
"""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Optional

from lingonav.training.bc import BCConfig
from lingonav.training.demos import DemoConfig
from lingonav.training.ppo import PPOConfig

try:  # the CLI needs tyro (the ``learn`` extra); the trainers themselves do not
    import tyro

    _FLAT = tyro.conf.arg(name="")  # the trainer config's fields without a prefix: --total-steps, not --ppo.total-steps
except ImportError:  # pragma: no cover - exercised only without the extra
    tyro = None
    _FLAT = None


@dataclass
class PPORun:
    """Recurrent PPO on the PointNav episodes of a lingonav dataset (``lingonav dataset generate --task pointnav``)."""

    data: Path
    """Dataset directory with PointNav episodes."""
    out: Path
    """Run directory: log.csv, checkpoint.pt (created)."""
    split: str = "train"
    """Split whose episodes are trained on."""
    resume: bool = False
    """Continue from OUT/checkpoint.pt (made with the same settings) instead of refusing to overwrite it."""
    tensorboard: Optional[Path] = None
    """Also log every number of log.csv to TensorBoard event files here (the ``tensorboard`` extra)."""
    ppo: Annotated[PPOConfig, _FLAT] = field(default_factory=PPOConfig)


@dataclass
class BCRun:
    """Behaviour cloning of the shortest-path expert on a lingonav dataset's PointNav episodes.

    Expert demonstrations of the ``split`` episodes (and of ``val_split`` for the validation
    loss) are collected first and cached under OUT/demos (reused on a rerun)."""

    data: Path
    """Dataset directory with PointNav episodes."""
    out: Path
    """Run directory: demos/, log.csv, checkpoint.pt (created)."""
    split: str = "train"
    """Split whose episodes are demonstrated and trained on."""
    val_split: str = "val_unseen"
    """Split whose demonstrations give the validation loss and accuracy ('' for none)."""
    max_val: int = 200
    """At most this many validation episodes."""
    resume: bool = False
    """Continue from OUT/checkpoint.pt (made with the same settings) instead of refusing to overwrite it."""
    tensorboard: Optional[Path] = None
    """Also log every number of log.csv to TensorBoard event files here (the ``tensorboard`` extra)."""
    demos: DemoConfig = field(default_factory=DemoConfig)
    bc: Annotated[BCConfig, _FLAT] = field(default_factory=BCConfig)


TRAINERS: dict[str, tuple[type, str]] = {
    "ppo": (PPORun, "recurrent PPO (CleanRL-style loop) on PointNav"),
    "bc": (BCRun, "behaviour cloning of the shortest-path expert on PointNav"),
}


def parse_run(trainer: str, argv: list[str]) -> Any:
    """The :class:`PPORun` / :class:`BCRun` that ``argv`` describes (tyro exits 2 on bad flags)."""
    from lingonav.errors import OptionError

    if tyro is None:
        raise OptionError("train", "needs tyro: pip install 'lingonav[learn]'")
    cls, _ = TRAINERS[trainer]
    return tyro.cli(cls, args=argv, prog=f"lingonav train {trainer}", description=cls.__doc__)


def _claim_out(out: Path, resume: bool) -> None:
    from lingonav.errors import OutputError
    from lingonav.outdir import check_output_dir

    check_output_dir(out)
    if (out / "checkpoint.pt").exists() and not resume:
        raise OutputError(out, "already holds a checkpoint.pt", hint="add --resume to continue that run, or give --out another directory")


def _episodes(data: Path, split: str, limit: int | None = None) -> tuple[list[Any], dict[str, Any]]:
    from lingonav.datasets.generate import Dataset
    from lingonav.errors import OptionError

    ds = Dataset(data)
    if "pointnav" not in ds.tasks:
        raise OptionError("--data", f"{data} has no PointNav episodes (tasks: {', '.join(ds.tasks)}); "
                          "make some with lingonav dataset generate --task pointnav ...")
    eps = ds.episodes("pointnav", split)[:limit]
    if not eps:
        raise OptionError("--split", f"{data} has no PointNav episodes in split {split!r}")
    return eps, ds.scenes_for(eps)


def run_ppo(run: PPORun) -> Any:
    """Train PPO as ``run`` says; returns the :class:`~lingonav.training.ppo.PPOResult`."""
    from lingonav.training.ppo import train_ppo

    _claim_out(run.out, run.resume)
    episodes, scenes = _episodes(run.data, run.split)
    tb = _tensorboard(run.tensorboard, "ppo")
    try:
        return train_ppo(episodes, scenes, run.ppo, run.out, log=_printer(tb, ("update", "env_steps", "fps", "success", "spl",
                         "episode_return", "policy_loss", "value_loss", "entropy")), resume=run.resume)
    finally:
        if tb is not None:
            tb.close()


def run_bc(run: BCRun) -> Any:
    """Collect demonstrations and train BC as ``run`` says; returns the :class:`~lingonav.training.bc.BCResult`."""
    from lingonav.training.bc import train_bc
    from lingonav.training.demos import collect_demonstrations

    _claim_out(run.out, run.resume)
    episodes, scenes = _episodes(run.data, run.split)
    demos = dataclasses.replace(run.demos, sensors=tuple(run.bc.policy.inputs.sensors), resolution=run.bc.policy.inputs.resolution)
    train = collect_demonstrations(episodes, scenes, run.out / "demos" / run.split, demos).trajectories
    val: list[Any] = []
    if run.val_split:
        v_eps, v_scenes = _episodes(run.data, run.val_split, run.max_val)
        val = collect_demonstrations(v_eps, v_scenes, run.out / "demos" / run.val_split, demos).trajectories
    tb = _tensorboard(run.tensorboard, "bc")
    try:
        return train_bc(train, val, run.bc, run.out, log=_printer(tb, ("epoch", "train_loss", "train_accuracy", "val_loss",
                        "val_accuracy")), resume=run.resume)
    finally:
        if tb is not None:
            tb.close()


def _tensorboard(log_dir: Path | None, prefix: str) -> Any:
    if log_dir is None:
        return None
    from lingonav.training.tensorboard import TensorBoardLog

    return TensorBoardLog(log_dir, prefix=prefix)


def _printer(tb: Any, keys: tuple[str, ...]) -> Any:
    """A ``log=`` callback: one line per row on the console (and the row to TensorBoard)."""
    from dataclasses import asdict

    from lingonav.ui import console

    con = console()

    def log(row: Any) -> None:
        d = asdict(row)
        con.print("  ".join(f"{k} {d[k]:.4g}" if isinstance(d[k], float) else f"{k} {d[k]}" for k in keys))
        if tb is not None:
            tb(row)

    return log


def _run(args: argparse.Namespace) -> int:
    try:
        run = parse_run(args.command, list(args.passthrough_args))
    except SystemExit as e:  # tyro's --help (0) and its bad-option message (2)
        return e.code if isinstance(e.code, int) else 0
    result = (run_ppo if args.command == "ppo" else run_bc)(run)
    from lingonav.ui import console

    console().print(f"trained in {result.seconds:.0f} s; wrote {run.out}/log.csv and {run.out}/checkpoint.pt "
                    f"(lingonav evaluate --agent {run.out}/checkpoint.pt ...)")
    return 0


def add_cli(subparsers: argparse._SubParsersAction) -> None:
    for name, (cls, help_text) in TRAINERS.items():
        # tyro parses everything after the trainer's name (its own --help included).
        p = subparsers.add_parser(name, help=help_text, description=help_text, add_help=False)
        p.set_defaults(func=_run, passthrough=True)
