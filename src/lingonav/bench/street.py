"""``lingonav bench street``: procedural cities, trivial baselines, the seq2seq agent, the
directions-program agent, instruction patterns, the cross-city matrix and the part ablation.

What a run does (every number in the outputs comes from it):

1. builds ``--cities`` cities (the ten :data:`~lingonav.world.city.CITY_STYLES`), ``--regions``
   regions each (10: 7 train, 1 dev, 2 test), renders and encodes every (node, view);
2. samples ``--train-routes`` / ``--dev-routes`` / ``--test-routes`` routes per train / dev /
   test region with ``--style`` instructions (``google`` by default: Google-Maps-style
   directions); writes per-city statistics and the instruction-pattern distribution of both
   styles (``pattern_coverage``: which of the directions patterns of issue 18 the generator
   emits, how often, and the mean tokens per instruction beside the seed's 27.6);
3. per city, trains the seq2seq agent (teacher forcing, at most ``--epochs`` epochs, stopping
   after ``--patience`` epochs without progress on the dev region, the epoch chosen on the dev
   region's success) and the instruction-blind seq2seq (the same model and training, one
   padding token instead of the instruction), and evaluates on the city's test regions,
   through :func:`lingonav.tasks.loop.run_episodes` on
   :class:`~lingonav.tasks.street.StreetTaskBatch` (observations only): seq2seq, the
   baselines (go-straight-then-stop-at-the-mean-length, instruction-blind seq2seq, random
   walk), the directions-program agent (:class:`~lingonav.agents.street_agents.DirectionsProgramAgent`,
   trained on nothing, so every city is held out for it) and the shortest-path expert
   (privileged, the ceiling); success (stop within 40 m), oracle success, SPD, nDTW, error
   distance, TC, SED, SPL, and teacher-forced action accuracy (seq2seq, blind, go-straight);
4. findings: seq2seq vs instruction-blind per city (paired differences of success and SPD
   over test episodes), the program agent's success against the 50 % goal and against
   seq2seq, and whether the orientation and goal parts help (the program agent always; the
   seq2seq on the first city with ``--ablation``); a finding whose interval contains 0 is
   reported as undecided;
5. the cross-city matrix of the seq2seq agents (unless ``--no-cross-city``).

The defaults (:data:`DEFAULTS`) are issue 18's scale: 10 cities x 10 regions, 5,005 training
routes per city, model selection on the dev region, word embeddings of 128, in at most 90
minutes on 2 cores. At that scale an epoch of the seq2seq costs about 70 CPU seconds (the bi-LSTM
encoder over ~70-token instructions is compute-bound on one core, at about half its peak), so
the budget holds about 7 epochs per training, not the seed's 50: the default stops at 7 (or
after 3 without progress on the dev region), and its learning curves (``street_curves.png``)
show where that leaves each city. ``--epochs 50`` is the seed's schedule (hours); the JSON's
``timings["default_estimate"]`` (:func:`estimate_default_time`) extrapolates any run's stage
timings to the default size at its mean epochs, at the default's cap and at the seed's 50. The
seq2seq instruction-part ablation (3 more trainings) is ``--ablation``; the directions
program's part ablation needs no training and runs on every city. Every stage is jobs run
``--workers`` at a time, one process each: a city's build, a training (longest first), a city's
evaluation (its agents, the program ablation, its column of the cross-city matrix); every job
seeds itself, so the numbers do not depend on ``--workers``.
Speed: features are rendered once per (node, view) and cached; training is padded, bucketed,
teacher-forced batches over them; teacher-forced accuracy of a seq2seq is one batched pass;
greedy evaluation runs ``EVAL_WIDTH`` episodes side by side (``benchmarks/street_train_bench.py``
measures each against the path it replaced).

Checkpoints: every trained seq2seq agent is saved as a self-describing agent checkpoint
(:meth:`~lingonav.training.street_trainer.TrainedStreetAgent.save`, ``lingonav evaluate --agent
PATH.pt --task street`` runs it) in ``--out``'s ``checkpoints/street/<city>_<parts or blind>.pt``,
with the settings it was trained with (``meta["settings"]``: the city's data options and the
training config, ``--threads`` aside). ``--reuse-checkpoints DIR`` (an earlier run's ``--out``
or its checkpoints folder) loads an agent from there instead of training it when its settings
are this run's, refuses (naming every differing field) when they are not, and trains the ones
that are missing; the results are those of the run that trained them (only timings differ).
``--tensorboard DIR`` writes each training's log rows (loss, accuracies, dev success, seconds,
per epoch) to ``DIR/<city>_<parts or blind>/`` (the ``tensorboard`` extra).

Outputs in ``--out`` (default ``benchmarks/results``): ``street.md``, ``street.json``
(``size`` and every option recorded; ``checkpoints``: which agents were trained, which reused), ``street_heatmap_{success,action_accuracy}.png``,
``street_curves.png``, ``street_stats.png``. Intervals are 95%: Wilson score intervals for
the rates (success, oracle success, TC), percentile bootstrap over test episodes for the
other metrics and for the paired differences (:func:`lingonav.metrics.core.summarize_many`,
:func:`~lingonav.metrics.core.paired_difference`; the test episodes of a city share two
regions, so the intervals treat routes as the unit).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from collections import Counter
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from lingonav.errors import OptionError
from lingonav.parallel import Executor, default_workers

PART_VARIANTS: dict[str, tuple[str, ...]] = {
    "route only": ("route",),
    "+ orientation": ("orientation", "route"),
    "+ goal description": ("route", "goal"),
    "all": ("orientation", "route", "goal"),
}
HEATMAP_METRICS = ("success", "action_accuracy")
#: Row order of the agent tables.
AGENT_ORDER = ("seq2seq", "instruction-blind seq2seq", "go straight, stop at mean length", "random walk", "directions program",
               "expert (privileged)")  # fmt: skip
#: Metrics of every table row (per-episode values from StreetTaskBatch.result).
ROW_METRICS = ("success", "oracle_success", "spd", "ndtw", "error_distance", "tc", "sed", "spl")
#: The directions patterns of issue 18 item 1 and the generator's name for each (None: cannot arise).
TARGET_PATTERNS: dict[str, str | None] = {
    "Head <dir> on <street> toward <street>": "head_toward",
    "Turn left/right at the <nth> cross street onto <street>": "turn_nth_cross_street",
    "Turn left/right onto <street>": "turn",
    "Slight left/right onto <street>": "slight",
    "Keep left/right": "keep",
    "Make a U-turn": "u_turn",
    "<street> turns right and becomes <street>": "turns_and_becomes",
    "Continue onto <street>": "continue_onto",
    "Turn left to stay on <street>": None,
    "Turn right after <landmark> (on the left)": "turn_after_landmark",
    "Destination will be on the left/right": "destination_side",
}
SEED_TOKENS = 27.6  # mean tokens per instruction in the seed's data (Google Directions)
SEED_EPOCHS = 50  # the seed's training epochs
#: Defaults of the full run; any other value makes the run's "size" "custom" (or the --size label).
#: Issue 18's spec: 10 cities x 10 regions (7 train, 1 dev, 2 test), >= 5k training routes per
#: city (7 x 715 = 5,005), in at most 90 minutes on 2 cores. That budget allows about 7 epochs
#: per training at this scale, not the seed's 50 (module docstring): at most 7, stopping after 3
#: without progress on the dev region. (In the default run every training went to 7: the seq2seq
#: still improving, most blind models' dev loss still falling by over 1 % within 3 epochs.)
DEFAULTS = {"cities": 10, "regions": 10, "train_routes": 715, "dev_routes": 200, "test_routes": 200, "epochs": 7,
            "patience": 3, "min_delta": 0.01, "region_size": 1000.0}  # fmt: skip


#: Episodes run side by side when evaluating an agent (StreetTaskBatch slots).
EVAL_WIDTH = 128

#: Defaults of the Touchdown-graph part (any other value makes its "size" "custom").
TOUCHDOWN_DEFAULTS = {"touchdown_routes": 300, "touchdown_train_routes": 2000}


def configure(parser: argparse.ArgumentParser) -> None:
    d = DEFAULTS
    parser.add_argument("--cities", type=int, default=d["cities"], help="number of cities (styles), 1-10 (default 10)")
    parser.add_argument("--regions", type=int, default=d["regions"], help="regions per city (default 10: 7 train, 1 dev, 2 test)")
    parser.add_argument("--train-routes", type=int, default=d["train_routes"], help="routes per train region (default 715: 5,005 per city)")
    parser.add_argument("--dev-routes", type=int, default=d["dev_routes"], help="routes of the dev region (model selection, early stopping; default 200)")
    parser.add_argument("--test-routes", type=int, default=d["test_routes"], help="routes per test region (default 200)")
    parser.add_argument("--epochs", type=int, default=d["epochs"], help=f"most training epochs per agent (default {d['epochs']}: what fits 90 minutes on 2 cores; the seed trained {SEED_EPOCHS})")
    parser.add_argument("--patience", type=int, default=d["patience"],
                        help="stop training after this many epochs without a better dev success or a dev loss lower by "
                             f"--min-delta (0: every epoch; default {d['patience']})")
    parser.add_argument("--min-delta", type=float, default=d["min_delta"],
                        help="relative decrease of the dev loss that counts as progress for --patience (default 0.01)")
    parser.add_argument("--region-size", type=float, default=d["region_size"], help="region side in metres (default 1000)")
    parser.add_argument("--style", default="google", choices=("google", "classic"), help="instruction style (default google)")
    parser.add_argument("--batch-size", type=int, default=32)
    parser.add_argument("--optimizer", default="adam", choices=("sgd", "adam"),
                        help="training optimizer (default adam: SGD at lr 0.001 stays at the language-blind prior for many epochs)")
    parser.add_argument("--lr", type=float, default=0.001, help="learning rate (default 0.001)")
    parser.add_argument("--momentum", type=float, default=0.9, help="SGD momentum (default 0.9)")
    parser.add_argument("--threads", type=int, default=1, help="torch.set_num_threads per training (default 1)")
    parser.add_argument("--workers", type=int, default=default_workers(),
                        help=f"jobs run side by side, one process each: a city's build, a training, a city's evaluation "
                             f"(default: the cores, {default_workers()} here)")  # fmt: skip
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--size", default=None, help="a label for the run's size recorded in the JSON (default: 'default' or 'custom')")
    parser.add_argument("--ablation", action=argparse.BooleanOptionalAction, default=False,
                        help="also train the seq2seq instruction-part ablation on the first city (3 more seq2seq trainings: "
                             "timings.default_estimate gives their cost; default off: the directions program's part ablation "
                             "runs on every city either way)")  # fmt: skip
    parser.add_argument("--no-cross-city", action="store_true", help="skip the cross-city matrix")
    parser.add_argument("--out", default="benchmarks/results", help="output folder (default benchmarks/results)")
    parser.add_argument("--reuse-checkpoints", default=None, metavar="DIR",
                        help="load trained agents from an earlier run's checkpoints (its --out, or OUT/checkpoints) instead of "
                             "training them; refused when their settings differ (default: train every agent)")  # fmt: skip
    parser.add_argument("--tensorboard", default=None, metavar="DIR",
                        help="also log every training's per-epoch numbers to TensorBoard under DIR (the tensorboard extra)")
    parser.add_argument("--touchdown-graph", default=None, metavar="DIR",
                        help="the real Touchdown graph (a folder with nodes.txt and links.txt, e.g. lil-lab/touchdown's graph/): "
                             "evaluate the agents on it too, into street_touchdown.json/.md (skipped when absent)")  # fmt: skip
    parser.add_argument("--touchdown-only", action="store_true", help="run only the Touchdown-graph part (needs --touchdown-graph)")
    parser.add_argument("--touchdown-routes", type=int, default=TOUCHDOWN_DEFAULTS["touchdown_routes"],
                        help=f"test routes sampled on the Touchdown graph (default {TOUCHDOWN_DEFAULTS['touchdown_routes']})")  # fmt: skip
    parser.add_argument("--touchdown-train-routes", type=int, default=TOUCHDOWN_DEFAULTS["touchdown_train_routes"],
                        help="routes the seq2seq (no views) is trained on there (default "
                             f"{TOUCHDOWN_DEFAULTS['touchdown_train_routes']}; the training options are the bench's)")  # fmt: skip
    parser.add_argument("--no-touchdown-seq2seq", action="store_true", help="skip the seq2seq (no views) on the Touchdown graph")
    parser.add_argument("--touchdown-commit", default=None, help="the commit of the graph files, recorded in the JSON (e.g. lil-lab/touchdown's)")
    parser.set_defaults(func=run)


INTERVALS = ("95%: Wilson score intervals for success, oracle success and TC; percentile bootstrap over test "
             "episodes (1000 resamples) for the other metrics and the paired differences "
             "(lingonav.metrics.core.summarize_many / paired_difference)")  # fmt: skip


def _summ(values: dict[str, np.ndarray], seed: int) -> dict[str, dict[str, Any]]:
    from lingonav.metrics.core import summarize_many

    methods = {k: ("wilson" if k in ("success", "oracle_success", "tc") else "bootstrap") for k in values}
    return {k: s.to_dict() for k, s in summarize_many(values, seed=seed, method=methods).items()}


def _diff(a: Any, b: Any, seed: int) -> dict[str, Any]:
    from lingonav.metrics.core import paired_difference

    return paired_difference(np.asarray(a, dtype=float), np.asarray(b, dtype=float), seed=seed).to_dict()


def _verdict(d: dict[str, Any], better: str = "higher") -> str:
    """``holds`` / ``reversed`` / ``undecided`` for "a beats b" from a paired interval."""
    lo, hi = d["lo"], d["hi"]
    if better == "lower":
        lo, hi = -hi, -lo
    return "holds" if lo > 0 else "reversed" if hi < 0 else "undecided"


def _fmt(s: dict[str, Any], pct: bool = True, digits: int = 1) -> str:
    k = 100.0 if pct else 1.0
    return f"{s['mean'] * k:.{digits}f} [{s['lo'] * k:.{digits}f}, {s['hi'] * k:.{digits}f}]"


def pattern_report(texts_by_style: dict[str, list[str]]) -> dict[str, Any]:
    """Sentence-pattern counts per style, the issue's target patterns covered, and tokens per instruction."""
    from lingonav.language.route_instructions import _sentences, sentence_pattern
    from lingonav.language.speaker import tokenize

    out: dict[str, Any] = {"seed_tokens_per_instruction": SEED_TOKENS, "styles": {}}
    for style, texts in texts_by_style.items():
        counts: Counter[str] = Counter()
        units: Counter[str] = Counter()
        for t in texts:
            for s in _sentences(t):
                counts[sentence_pattern(s)] += 1
                for unit in ("m", "km", "ft", "mi"):
                    if s.startswith("In ") and f" {unit}, " in s:
                        units[unit] += 1
        total = sum(counts.values())
        targets = {}
        for label, name in TARGET_PATTERNS.items():
            n = counts.get(name, 0) if name else 0
            targets[label] = {"pattern": name, "sentences": n, "fraction": n / max(1, total), "generated": n > 0}
        covered = sum(v["generated"] for v in targets.values())
        out["styles"][style] = {
            "instructions": len(texts),
            "sentences": total,
            "patterns": dict(sorted(counts.items(), key=lambda kv: -kv[1])),
            "target_patterns": targets,
            "target_patterns_generated": covered,
            "target_patterns_total": len(TARGET_PATTERNS),
            "sentences_in_target_patterns": sum(v["sentences"] for v in targets.values()) / max(1, total),
            "distance_units": dict(units),
            "tokens_per_instruction": float(np.mean([len(tokenize(t)) for t in texts])) if texts else 0.0,
        }
    return out


def _command(opts: dict[str, Any]) -> str:
    """The command line of a run's options (the bench's own; the Touchdown ones only with a graph)."""
    skip = {"passthrough_args", "passthrough", "debug"}
    if not opts.get("touchdown_graph"):
        skip |= {"touchdown_routes", "touchdown_train_routes", "no_touchdown_seq2seq", "touchdown_commit", "touchdown_only"}
    return "lingonav bench street " + " ".join(
        f"--{k.replace('_', '-')}" + ("" if isinstance(v, bool) else f" {v}")
        for k, v in opts.items() if k not in skip and v is not False and v is not None and not isinstance(v, (list, dict))
    )  # fmt: skip


def _now() -> tuple[float, float]:
    """``(wall, CPU)`` seconds now (``perf_counter``, ``process_time``)."""
    return time.perf_counter(), time.process_time()


def _since(t: tuple[float, float]) -> float:
    return time.perf_counter() - t[0]


def _mark(wall: dict[str, Any], cpu: dict[str, float], key: str, t: tuple[float, float]) -> None:
    """Record the wall and the CPU seconds since ``t`` (:func:`_now`) under ``key``."""
    wall[key] = time.perf_counter() - t[0]
    cpu[key] = time.process_time() - t[1]


def estimate_default_time(
    timings: dict[str, Any], args: argparse.Namespace, logs: dict[str, Any], stats: dict[str, Any], clock: str = "wall"
) -> dict[str, Any]:
    """Seconds the default run (:data:`DEFAULTS`) would take on this machine, extrapolated
    stage by stage from this run's own timings: building and rendering per square kilometre
    of region, route sampling per route, training per (route, epoch) of each model (seq2seq,
    instruction-blind) plus the dev evaluation per (dev route, epoch), evaluation per test
    route, the cross-city matrix per (pair, test route). The default's epochs per training are
    not known before it runs (early stopping): the estimate is given at this run's mean
    epochs per training and at the cap (every training running ``epochs``). Routes of a run
    with another region size differ in length, so its per-route costs carry over less well.

    ``clock``: ``"wall"`` (``timings`` are wall seconds, the logs' ``train_seconds``) or
    ``"cpu"`` (CPU seconds of the process, the logs' ``train_cpu_seconds``): on a machine
    shared with other work the CPU seconds are what the run would take alone (one torch
    thread; the renderer's parallel loops make them an upper bound there)."""
    tkey, dkey = ("train_seconds", "dev_seconds") if clock == "wall" else ("train_cpu_seconds", "dev_cpu_seconds")
    d = DEFAULTS
    cities, regions = args.cities, args.regions
    area = cities * regions * (args.region_size / 1000.0) ** 2
    d_area = d["cities"] * d["regions"] * (d["region_size"] / 1000.0) ** 2
    train_n = {n: stats[n]["train_routes"] for n in stats}
    per: dict[str, float] = {}
    epochs: list[float] = []
    dev_per: list[float] = []
    for who in ("seq2seq", "seq2seq_blind"):
        route_epochs = sum(train_n[n] * len(logs[n][who]) for n in logs)
        secs = sum(r.get(tkey, r.get("seconds", 0.0)) for n in logs for r in logs[n][who])
        per[who] = secs / max(1, route_epochs)
        epochs += [len(logs[n][who]) for n in logs]
        dev_per += [r[dkey] / max(1, stats[n]["dev_routes"]) for n in logs for r in logs[n][who] if dkey in r]
    dev_route_epoch = float(np.mean(dev_per)) if dev_per else 0.0
    sampled = sum(stats[n]["train_routes"] + stats[n]["dev_routes"] + 2 * stats[n]["test_routes"] for n in stats)
    d_train, d_dev, d_test = 7 * d["train_routes"], d["dev_routes"], 2 * d["test_routes"]
    d_sampled = d["cities"] * (d_train + d_dev + 2 * d_test)
    test_n = sum(stats[n]["test_routes"] for n in stats)
    eval_s = sum(v for k, v in timings.items() if k.startswith("evaluate_") and isinstance(v, float))
    ablation_program = timings.get("ablation_directions_program_s", 0.0) / max(1, test_n)
    pairs = cities * (cities - 1)
    cross = timings.get("cross_city_s", 0.0) / max(1, pairs * test_n / cities) if pairs else None
    fixed = {
        "generate_cities_s": timings["generate_cities_s"] / area * d_area,
        "render_features_s": timings["render_features_s"] / area * d_area,
        "sample_routes_s": timings["sample_routes_s"] / max(1, sampled) * d_sampled,
        "evaluate_s": eval_s / max(1, test_n) * d["cities"] * d_test,
        "ablation_directions_program_s": ablation_program * d["cities"] * d_test,
        "cross_city_s": None if cross is None else cross * d["cities"] * (d["cities"] - 1) * d_test,
    }

    def training(e: float) -> dict[str, float]:
        # 10 cities x (seq2seq + blind); the seq2seq ablation (--ablation, not the default) would
        # add 3 seq2seq trainings on the first city, given apart.
        s2s = d["cities"] * d_train * e * per["seq2seq"]
        blind = d["cities"] * d_train * e * per["seq2seq_blind"]
        dev = 2 * d["cities"] * d_dev * e * dev_route_epoch
        return {"train_seq2seq_s": s2s, "train_blind_s": blind, "dev_evaluation_s": dev,
                "not_in_total_with_ablation_s": 3 * (d_train * per["seq2seq"] + d_dev * dev_route_epoch) * e}  # fmt: skip

    mean_e = float(np.mean(epochs)) if epochs else float(args.epochs)
    out: dict[str, Any] = {
        "clock": clock,
        "basis": f"this run ({cities} cities x {regions} regions of {args.region_size:.0f} m, {train_n and min(train_n.values())} "
                 f"training routes per city, torch threads {args.threads}), scaled stage by stage to the defaults",
        "seconds_per_route_epoch": per, "dev_seconds_per_route_epoch": dev_route_epoch,
        "fixed_stages_s": fixed, "unmeasured": [k for k, v in fixed.items() if v is None],
    }  # fmt: skip
    base = sum(v for v in fixed.values() if v is not None)
    workers = max(1, default_workers())
    out["workers"] = workers
    for label, e in (("at_this_runs_mean_epochs", mean_e), ("at_the_epoch_cap", float(d["epochs"])),
                     ("at_the_seeds_epochs", float(SEED_EPOCHS))):  # fmt: skip
        t = training(e)
        # Every stage is jobs run --workers at a time (default: the cores): a city's build, a
        # training, a city's evaluation. It shrinks by about that factor (20 trainings of two
        # sizes: the seq2seq ones are 2x the blind ones; 10 cities).
        total = base + t["train_seq2seq_s"] + t["train_blind_s"] + t["dev_evaluation_s"]
        out[label] = {"epochs_per_training": e, **t, "total_s": total, "total_s_with_workers": total / workers}
    return out


def _prepare_city(job: dict[str, Any]) -> dict[str, Any]:
    """One city of the run (a worker job): its regions (``job["name"]``, the ``k``-th style,
    seed ``seed + k``), their rendered view features, and its train / dev / test routes (and
    the test routes' texts in the other instruction style, for the pattern report), with the
    wall and CPU seconds of each part."""
    from lingonav.tasks.street import FeatureTable, sample_routes
    from lingonav.world.city import CITY_STYLES, City, generate_region

    wall: dict[str, Any] = {}
    cpu: dict[str, float] = {}
    n, k, seed, style_name = job["name"], job["k"], job["seed"], job["style"]
    t = _now()
    style = replace(CITY_STYLES[n], size=float(job["region_size"]))
    city = City(n, style, seed + k, [generate_region(style, seed + k, i) for i in range(job["regions"])])
    _mark(wall, cpu, "generate_cities_s", t)
    t = _now()
    table = FeatureTable(city.regions)
    _mark(wall, cpu, "render_features_s", t)
    t = _now()
    other = "classic" if style_name == "google" else "google"
    out = {
        "name": n, "city": city, "table": table,
        "train": [e for r in city.split("train") for e in sample_routes(r, job["train_routes"], seed, style=style_name)],
        "dev": [e for r in city.split("dev") for e in sample_routes(r, job["dev_routes"], seed + 2, style=style_name)],
        "test": [e for r in city.split("test") for e in sample_routes(r, job["test_routes"], seed + 1, style=style_name)],
        "other_texts": [e.instruction for r in city.split("test") for e in sample_routes(r, job["test_routes"], seed + 1, style=other)],
    }  # fmt: skip
    _mark(wall, cpu, "sample_routes_s", t)
    return out | {"wall": wall, "cpu": cpu}


#: What :func:`_train_job` reads: set by :func:`run` before its worker processes fork (they
#: share it copy-on-write), cleared after.
_TRAIN_CONTEXT: dict[str, Any] = {}


def _train_config(args: argparse.Namespace, parts: tuple[str, ...], blind: bool) -> Any:
    from lingonav.training.street_trainer import StreetTrainConfig

    return StreetTrainConfig(
        epochs=args.epochs, batch_size=args.batch_size, learning_rate=args.lr, momentum=args.momentum, seed=args.seed,
        threads=args.threads, parts=parts, blind=blind, patience=args.patience, optimizer=args.optimizer, min_delta=args.min_delta,
    )  # fmt: skip


def _train_job(job: dict[str, Any]) -> dict[str, Any]:
    """Train one seq2seq agent of ``job`` (city, label, config, settings) on the city in
    :data:`_TRAIN_CONTEXT`; its checkpoint dict and the wall and CPU seconds it took."""
    from lingonav.training.street_trainer import train_street_agent
    from lingonav.ui import console

    ctx, city, label = _TRAIN_CONTEXT, job["city"], job["label"]
    con = console()
    t = _now()
    tb = None
    if ctx.get("tensorboard"):
        from lingonav.training.tensorboard import TensorBoardLog

        tb = TensorBoardLog(Path(ctx["tensorboard"]) / job["name"][:-3], prefix="street", step_field="epoch")

    def log_fn(row: dict[str, float]) -> None:
        con.print(f"  [{label}] " + ", ".join(f"{k} {v:.3f}" for k, v in row.items()), markup=False)
        if tb is not None:
            tb(row)

    try:
        agent = train_street_agent(ctx["regions"][city], ctx["train_eps"][city], ctx["tables"][city], job["config"],
                                   dev_episodes=ctx["dev_eps"][city], log_fn=log_fn)  # fmt: skip
    finally:
        if tb is not None:
            tb.close()
    return {"checkpoint": agent.checkpoint(meta={"settings": job["settings"], "label": label}),
            "wall_s": time.perf_counter() - t[0], "cpu_s": time.process_time() - t[1]}  # fmt: skip


#: What :func:`_evaluate_city` reads: set by :func:`run` before its worker processes fork, cleared after.
_EVAL_CONTEXT: dict[str, Any] = {}


def _evaluate(ctx: dict[str, Any], agent: Any, city: str, tf: bool, cfg: Any = None, trained: Any = None) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Test-region metrics of ``agent`` (or of ``trained``'s policy) in ``city`` (of ``ctx``,
    :data:`_EVAL_CONTEXT`); with ``tf``, teacher-forced accuracy too: one batched pass for a
    trained seq2seq (the same numbers), the episode loop for any other agent."""
    from lingonav.tasks.loop import describe_agent
    from lingonav.tasks.street import StreetConfig
    from lingonav.training.street_trainer import (
        evaluate_street_agent,
        record_steps,
        seq2seq_teacher_forced_accuracy,
        teacher_forced_accuracy,
    )

    cfg = StreetConfig() if cfg is None else cfg
    regions = {r.id: r for r in ctx["cities"][city].regions}
    test_eps, table = ctx["test_eps"][city], ctx["tables"][city]
    if trained is not None:
        agent = trained.policy()
    per = evaluate_street_agent(agent, regions, test_eps, cfg, batch_size=EVAL_WIDTH)
    values = {k: np.array([m[k] for m in per], dtype=float) for k in ROW_METRICS}
    if tf and trained is not None:
        steps = ctx.setdefault("test_steps", {})
        if city not in steps:
            steps[city] = record_steps(regions, test_eps, table)
        values["action_accuracy"] = seq2seq_teacher_forced_accuracy(trained, regions, test_eps, table, steps=steps[city], parts=cfg.parts)
    elif tf:
        values["action_accuracy"] = teacher_forced_accuracy(agent, regions, test_eps, cfg, batch_size=EVAL_WIDTH)
    row = _summ(values, ctx["seed"])
    row["agent"] = describe_agent(agent)
    return row, values


def _evaluate_city(city: str) -> dict[str, Any]:
    """Everything measured on ``city``'s test routes (a worker job of :func:`run`): each agent's
    row and per-episode values, the directions program's success per instruction-part variant,
    the seq2seq ablation's agents (on the first city, when trained), and the cross-city column
    (each other city's seq2seq here); with the wall and CPU seconds of each part."""
    from lingonav.agents.baselines import ExpertAgent
    from lingonav.agents.street_agents import (
        DirectionsProgramAgent,
        GoStraightAgent,
        RandomWalkAgent,
    )
    from lingonav.tasks.street import StreetConfig
    from lingonav.training.street_trainer import mean_route_steps

    ctx, seed, trained = _EVAL_CONTEXT, _EVAL_CONTEXT["seed"], _EVAL_CONTEXT["trained"]
    all_parts = PART_VARIANTS["all"]
    wall: dict[str, Any] = {}
    cpu: dict[str, float] = {}
    t = _now()
    moves = mean_route_steps(ctx["train_eps"][city])
    agents = {
        "seq2seq": (None, True, trained[(city, all_parts, False)]),
        "instruction-blind seq2seq": (None, True, trained[(city, all_parts, True)]),
        "go straight, stop at mean length": (GoStraightAgent(int(round(moves))), True, None),
        "random walk": (RandomWalkAgent(seed, 1.0 / moves), False, None),
        "directions program": (DirectionsProgramAgent(), False, None),
        "expert (privileged)": (ExpertAgent(), False, None),
    }
    results, values = {}, {}
    for label, (agent, tf, model) in agents.items():
        results[label], values[label] = _evaluate(ctx, agent, city, tf, trained=model)
    results["go straight, stop at mean length"]["moves"] = int(round(moves))
    _mark(wall, cpu, f"evaluate_{city}_s", t)
    t = _now()
    # Every part (PART_VARIANTS["all"], StreetConfig's default) is the "directions program" row above.
    program = {label: values["directions program"]["success"] if label == "all"
               else _evaluate(ctx, DirectionsProgramAgent(), city, False, StreetConfig(parts=parts))[1]["success"]
               for label, parts in PART_VARIANTS.items()}  # fmt: skip
    _mark(wall, cpu, "ablation_directions_program_s", t)
    out: dict[str, Any] = {"results": results, "values": values, "program_ablation": program, "seq2seq_ablation": {}, "cross": {}}
    if ctx["ablation"] and city == ctx["names"][0]:
        t = _now()
        out["seq2seq_ablation"] = {
            label: _evaluate(ctx, None, city, True, StreetConfig(parts=parts), trained=trained[(city, parts, False)])[1]
            for label, parts in PART_VARIANTS.items() if label != "all"
        }  # fmt: skip
        _mark(wall, cpu, "ablation_seq2seq_s", t)
    if ctx["cross_city"]:
        t = _now()
        out["cross"] = {src: _evaluate(ctx, None, city, True, trained=trained[(src, all_parts, False)])[0]
                        for src in ctx["names"] if src != city}  # fmt: skip
        _mark(wall, cpu, "cross_city_s", t)
    return out | {"wall": wall, "cpu": cpu}


def _train_settings(args: argparse.Namespace, city: str, config: Any, views: Any) -> dict[str, Any]:
    """What a seq2seq agent of ``city`` is trained with (a checkpoint's ``meta["settings"]``,
    compared by ``--reuse-checkpoints``): the options that make the city's regions and routes,
    the view features, and the training config (``threads`` aside: it changes no setting)."""
    from dataclasses import asdict

    data = {k: getattr(args, k) for k in ("regions", "region_size", "train_routes", "dev_routes", "style", "seed")}
    train = {k: v for k, v in asdict(config).items() if k != "threads"}
    return {"city": city, "data": data, "views": asdict(views), "train": train}


def run(args: argparse.Namespace) -> int:
    if args.touchdown_only:
        if not args.touchdown_graph:
            raise OptionError("--touchdown-only", "needs --touchdown-graph DIR (a folder with nodes.txt and links.txt)")
        run_touchdown(args)
        return 0
    if not args.region_size >= 300.0:
        raise OptionError("--region-size", f"must be at least 300 m (routes are 200-1400 m long), got {args.region_size}")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from lingonav.agents.checkpoint import (
        checkpoint_folder,
        reuse_checkpoint,
        save_checkpoint_file,
    )
    from lingonav.language.speaker import instruction_stats, tokenize
    from lingonav.tasks.street import view_features
    from lingonav.training.street_trainer import TrainedStreetAgent
    from lingonav.ui import console
    from lingonav.world.city import CITY_STYLES

    if args.tensorboard:  # fail now, not after the cities are built, when the extra is missing
        from lingonav.training.tensorboard import TensorBoardLog  # noqa: F401

    con = console()
    if not 1 <= args.cities <= len(CITY_STYLES):
        raise OptionError("--cities", f"must be in 1..{len(CITY_STYLES)}, got {args.cities}")
    if args.regions < 10:
        raise OptionError("--regions", "needs at least 10 regions (7 train, 1 dev, 2 test)")
    t_start = _now()
    load_start = list(os.getloadavg())
    timings: dict[str, Any] = {}
    cpu_timings: dict[str, float] = {}
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    opts = {k: v for k, v in vars(args).items() if k not in ("func", "entry", "command")}
    size = args.size or ("default" if all(opts[k] == v for k, v in DEFAULTS.items()) else "custom")
    ck_dir = out_dir / "checkpoints" / "street"
    reuse_dir = checkpoint_folder(args.reuse_checkpoints, "street") if args.reuse_checkpoints else None

    # 1-2. Cities, features, routes: one job per city, --workers at a time.
    names = list(CITY_STYLES)[: args.cities]
    t0 = _now()
    city_args = {k: getattr(args, k) for k in ("seed", "region_size", "regions", "train_routes", "dev_routes", "test_routes", "style")}
    with Executor("local", workers=max(1, min(args.workers, len(names)))) as ex:
        prepared = ex.map(_prepare_city, [{"name": n, "k": k, **city_args} for k, n in enumerate(names)])
    cities = {p["name"]: p["city"] for p in prepared}
    tables = {p["name"]: p["table"] for p in prepared}
    train_eps = {p["name"]: p["train"] for p in prepared}
    dev_eps = {p["name"]: p["dev"] for p in prepared}
    test_eps = {p["name"]: p["test"] for p in prepared}
    classic_texts = [t for p in prepared for t in p["other_texts"]]
    # The stage keys hold the work (summed over the cities' jobs); prepare_cities_elapsed_s the stage's wall time.
    for key in ("generate_cities_s", "render_features_s", "sample_routes_s"):
        timings[key] = sum(p["wall"][key] for p in prepared)
        cpu_timings[key] = sum(p["cpu"][key] for p in prepared)
    _mark(timings, cpu_timings, "prepare_cities_elapsed_s", t0)
    con.print(f"cities built in {_since(t_start):.0f} s")
    texts_main = [e.instruction for n in names for e in train_eps[n] + test_eps[n]]
    patterns = pattern_report({args.style: texts_main, ("classic" if args.style == "google" else "google"): classic_texts})

    stats: dict[str, Any] = {}
    for n, c in cities.items():
        eps = train_eps[n] + dev_eps[n] + test_eps[n]
        ist = instruction_stats([e.instruction for e in eps])
        steps = np.array([len(e.path) - 1 for e in eps])
        metres = np.array([e.distance for e in eps])
        stats[n] = {
            "regions": len(c.regions),
            "points": int(sum(len(r.graph) for r in c.regions)),
            "intersections": int(sum(len(r.intersections) for r in c.regions)),
            "shops": int(sum(sum(b.kind == "shop" for b in r.buildings) for r in c.regions)),
            "train_routes": len(train_eps[n]), "dev_routes": len(dev_eps[n]), "test_routes": len(test_eps[n]),
            "vocabulary": ist["vocabulary"],
            "instruction_tokens_mean": ist["mean_length"],
            "instruction_tokens_min": ist["min_length"],
            "instruction_tokens_max": ist["max_length"],
            "path_steps_mean": float(steps.mean()),
            "path_steps_std": float(steps.std()),
            "path_metres_mean": float(metres.mean()),
            "path_metres_std": float(metres.std()),
            "signs_per_view": float(np.mean([[len(v) for v in node] for r in c.regions for node in view_features(r).signs])),
        }  # fmt: skip
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    for n in names:
        eps = train_eps[n] + test_eps[n]
        axes[0].hist([len(tokenize(e.instruction)) for e in eps], bins=30, histtype="step", label=n)
        axes[1].hist([len(e.path) - 1 for e in eps], bins=30, histtype="step", label=n)
        axes[2].hist([e.distance for e in eps], bins=30, histtype="step", label=n)
    for ax, title in zip(axes, ("instruction length (tokens)", "path length (steps)", "path length (m)")):
        ax.set_title(title)
        ax.legend()
    fig.tight_layout()
    fig.savefig(out_dir / "street_stats.png", dpi=100)
    plt.close(fig)

    checkpoints: dict[str, Any] = {"dir": str(ck_dir), "reused_from": None if reuse_dir is None else str(reuse_dir),
                                   "trained": [], "reused": []}  # fmt: skip

    # 3a. Train every seq2seq agent: each city's seq2seq and instruction-blind one, and the
    # ablation's three on the first city; checkpoints of the same settings are reused, the rest
    # trained --workers at a time (one process each, one torch thread; the same numbers as in
    # one process: every training seeds itself).
    # Longest first (the seq2seq trainings cost about twice the blind ones), so the last jobs
    # to finish are short ones and no worker idles long at the end.
    plan = [(n, PART_VARIANTS["all"], False) for n in names]
    if args.ablation:
        plan += [(names[0], parts, False) for label, parts in PART_VARIANTS.items() if label != "all"]
    plan += [(n, PART_VARIANTS["all"], True) for n in names]
    trained_agents: dict[tuple[str, tuple[str, ...], bool], Any] = {}
    jobs: list[dict[str, Any]] = []
    t_train = _now()
    for city, parts, blind in plan:
        cfg = _train_config(args, parts, blind)
        label = f"{city} {'blind' if blind else '+'.join(parts)}"
        name = f"{label.replace(' ', '_')}.pt"
        settings = _train_settings(args, city, cfg, tables[city].config)
        reused = reuse_checkpoint(reuse_dir / name, settings) if reuse_dir is not None else None
        if reused is not None:
            trained_agents[(city, parts, blind)] = TrainedStreetAgent.from_checkpoint(reused)
            if (reuse_dir / name).resolve() != (ck_dir / name).resolve():  # type: ignore[operator]
                save_checkpoint_file(ck_dir / name, reused)
            checkpoints["reused"].append(name)
            con.print(f"  [{label}] reused {reuse_dir / name} (trained with the same settings)", markup=False)  # type: ignore[operator]
        else:
            jobs.append({"key": (city, parts, blind), "label": label, "name": name, "settings": settings, "config": cfg})

    def trained_one(i: int, out: dict[str, Any]) -> None:
        job = jobs[i]
        agent = TrainedStreetAgent.from_checkpoint(out["checkpoint"])
        save_checkpoint_file(ck_dir / job["name"], out["checkpoint"])
        trained_agents[job["key"]] = agent
        timings[f"train_{job['label'].replace(' ', '_')}_s"] = out["wall_s"]
        cpu_timings[f"train_{job['label'].replace(' ', '_')}_s"] = out["cpu_s"]
        con.print(f"  [{job['label']}] trained: {len(agent.log)} epochs (chose {agent.best_epoch}) in {out['wall_s']:.0f} s", markup=False)

    _TRAIN_CONTEXT.update(regions={n: c.regions for n, c in cities.items()}, train_eps=train_eps, dev_eps=dev_eps, tables=tables,
                          tensorboard=args.tensorboard)  # fmt: skip
    try:
        workers = max(1, min(args.workers, len(jobs)))
        with Executor("local", workers=workers) as ex:
            ex.map(_train_job, [{k: v for k, v in j.items() if k != "key"} | {"city": j["key"][0]} for j in jobs], on_done=trained_one)
    finally:
        _TRAIN_CONTEXT.clear()
    checkpoints["trained"] = [j["name"] for j in jobs]  # in the plan's order, not the order they finished in
    _mark(timings, cpu_timings, "train_all_s", t_train)
    timings["train_workers"] = workers if jobs else 0

    # 3b. Per city, a job each (--workers at a time): every agent on the city's test regions, the
    # directions program's part ablation, the seq2seq ablation (first city), and the cross-city
    # column (every other city's seq2seq on these test routes).
    _EVAL_CONTEXT.update(cities=cities, tables=tables, train_eps=train_eps, test_eps=test_eps, trained=trained_agents,
                         names=names, seed=args.seed, ablation=args.ablation, cross_city=not args.no_cross_city)  # fmt: skip
    t0 = _now()
    try:
        with Executor("local", workers=max(1, min(args.workers, len(names)))) as ex:
            evaluated = dict(zip(names, ex.map(_evaluate_city, names)))
    finally:
        _EVAL_CONTEXT.clear()
    _mark(timings, cpu_timings, "evaluate_elapsed_s", t0)
    results: dict[str, dict[str, Any]] = {}
    values: dict[str, dict[str, dict[str, np.ndarray]]] = {}
    training_logs: dict[str, Any] = {}
    for n in names:
        learned = trained_agents[(n, PART_VARIANTS["all"], False)]
        blind = trained_agents[(n, PART_VARIANTS["all"], True)]
        training_logs[n] = {"seq2seq": learned.log, "seq2seq_blind": blind.log,
                            "best_epoch": {"seq2seq": learned.best_epoch, "seq2seq_blind": blind.best_epoch}}  # fmt: skip
        ev = evaluated[n]
        results[n], values[n] = ev["results"], ev["values"]
        for key, secs in ev["wall"].items():  # the work of each part, summed over the cities' jobs
            timings[key] = timings.get(key, 0.0) + secs
            cpu_timings[key] = cpu_timings.get(key, 0.0) + ev["cpu"][key]
        con.print(f"{n}: evaluated in {ev['wall'][f'evaluate_{n}_s']:.0f} s; "
                  + ", ".join(f"{k} {v['success']['mean']:.3f}" for k, v in results[n].items()), markup=False)  # fmt: skip

    baselines = {n: {k: results[n][k] for k in ("go straight, stop at mean length", "instruction-blind seq2seq", "random walk")} for n in names}
    beyond = {n: results[n]["directions program"] for n in names}

    # 4. Findings.
    findings: dict[str, Any] = {"seq2seq_vs_instruction_blind": {}, "program_vs_seq2seq": {}, "program_success_goal_50": {}}
    for n in names:
        a, b = values[n]["seq2seq"], values[n]["instruction-blind seq2seq"]
        ds = _diff(a["success"], b["success"], args.seed)
        dd = _diff(a["spd"], b["spd"], args.seed)
        findings["seq2seq_vs_instruction_blind"][n] = {
            "success_difference": ds, "success_verdict": _verdict(ds),
            "spd_difference": dd, "spd_verdict": _verdict(dd, better="lower"),
            "holds": _verdict(ds) == "holds" or _verdict(dd, better="lower") == "holds",
        }  # fmt: skip
        dp = _diff(values[n]["directions program"]["success"], a["success"], args.seed)
        findings["program_vs_seq2seq"][n] = {"success_difference": dp, "verdict": _verdict(dp)}
        s = beyond[n]["success"]
        findings["program_success_goal_50"][n] = {"success": s, "verdict": "holds" if s["lo"] > 0.5 else "does not hold" if s["hi"] < 0.5 else "undecided"}
    held = sum(v["holds"] for v in findings["seq2seq_vs_instruction_blind"].values())
    findings["seq2seq_beats_blind_on_most_cities"] = {"cities": held, "of": len(names), "holds": held > len(names) / 2}

    # Part ablation: the program agent on every city (no training), the seq2seq on the first.
    ablation: dict[str, Any] = {"directions program": {}, "seq2seq": {}}
    for n in names:
        per_parts = evaluated[n]["program_ablation"]
        base = per_parts["route only"]
        ablation["directions program"][n] = {
            label: {"parts": list(PART_VARIANTS[label]), "success": _summ({"success": v}, args.seed)["success"],
                    "success_minus_route_only": _diff(v, base, args.seed), "verdict": _verdict(_diff(v, base, args.seed))}
            for label, v in per_parts.items()
        }  # fmt: skip
    if args.ablation:
        city = names[0]
        per_parts = {"all": values[city]["seq2seq"], **evaluated[city]["seq2seq_ablation"]}
        base = per_parts["route only"]
        ablation["seq2seq"][city] = {
            label: {"parts": list(PART_VARIANTS[label]), **_summ({k: v[k] for k in ("success", "oracle_success", "action_accuracy")}, args.seed),
                    "success_minus_route_only": _diff(v["success"], base["success"], args.seed),
                    "verdict": _verdict(_diff(v["success"], base["success"], args.seed))}
            for label, v in per_parts.items()
        }  # fmt: skip
    for who, by_city in ablation.items():
        for n, rows in by_city.items():
            for part in ("+ orientation", "+ goal description"):
                findings.setdefault("instruction_parts", {}).setdefault(who, {}).setdefault(n, {})[part] = rows[part]["verdict"]

    # 5. Cross-city matrix (seq2seq): the diagonal is the city's own row.
    matrix: dict[str, dict[str, Any]] = {}
    if not args.no_cross_city:
        matrix = {src: {dst: results[src]["seq2seq"] if src == dst else evaluated[dst]["cross"][src] for dst in names} for src in names}
    _mark(timings, cpu_timings, "total_s", t_start)

    # Plots: cross-city heatmaps and training curves.
    for metric in HEATMAP_METRICS if matrix else ():
        grid = np.array([[matrix[s][d][metric]["mean"] for d in names] for s in names]) * 100.0
        fig, ax = plt.subplots(figsize=(1.6 * len(names) + 2, 1.4 * len(names) + 1.5))
        im = ax.imshow(grid, cmap="viridis")
        for i in range(len(names)):
            for j in range(len(names)):
                ax.text(j, i, f"{grid[i, j]:.1f}", ha="center", va="center", color="w")
        ax.set_xticks(range(len(names)), names)
        ax.set_yticks(range(len(names)), names)
        ax.set_xlabel("target city (test regions)")
        ax.set_ylabel("source city (trained on)")
        ax.set_title(f"seq2seq {metric.replace('_', ' ')} (%)")
        fig.colorbar(im, ax=ax)
        fig.tight_layout()
        fig.savefig(out_dir / f"street_heatmap_{metric}.png", dpi=100)
        plt.close(fig)
    fig, axes = plt.subplots(1, 4, figsize=(20, 4.5))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, n in enumerate(names):
        for who, style in (("seq2seq", "-"), ("seq2seq_blind", "--")):
            log = training_logs[n][who]
            ep = [r["epoch"] for r in log]
            kw = {"color": colors[i % len(colors)], "label": f"{n} {'blind' if who.endswith('blind') else 'seq2seq'}"}
            axes[0].plot(ep, [r["loss"] for r in log], style, **kw)
            axes[1].plot(ep, [r.get("dev_loss", np.nan) for r in log], style, **kw)
            axes[2].plot(ep, [r.get("dev_success", np.nan) * 100 for r in log], style, **kw)
            axes[3].plot(ep, [r.get("dev_action_accuracy", np.nan) * 100 for r in log], style, **kw)
        gs = results[n]["go straight, stop at mean length"]["action_accuracy"]["mean"] * 100
        axes[3].axhline(gs, color=colors[i % len(colors)], linestyle=":", linewidth=0.8)
    for ax, title in zip(axes, ("training loss (per route)", "dev loss (per route)", "dev success (%)",
                                "dev teacher-forced accuracy (%); dotted: go straight (test)")):  # fmt: skip
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("epoch")
    axes[0].legend(fontsize=6, ncol=2)
    fig.tight_layout()
    fig.savefig(out_dir / "street_curves.png", dpi=100)
    plt.close(fig)

    timings["default_estimate"] = {"cpu": estimate_default_time(cpu_timings, args, training_logs, stats, "cpu"),
                                   "wall": estimate_default_time(timings, args, training_logs, stats, "wall")}  # fmt: skip
    result = {
        "benchmark": "street",
        "size": size,
        "command": _command(opts),
        "options": opts,
        "defaults": DEFAULTS,
        "machine": {"python": platform.python_version(), "processor": platform.processor() or platform.machine(),
                    "cpu_count": os.cpu_count(), "load_avg_start": load_start, "load_avg_end": list(os.getloadavg())},
        "intervals": INTERVALS,
        "stats": stats,
        "pattern_coverage": patterns,
        "results": results,
        "baselines": baselines,
        "beyond_seed": beyond,
        "findings": findings,
        "ablation": ablation,
        "cross_city": matrix,
        "training_logs": training_logs,
        "checkpoints": checkpoints,
        "timings": timings,
        "cpu_timings": cpu_timings,
    }
    if args.touchdown_graph:
        td = run_touchdown(args)
        result["touchdown_graph"] = {
            "results_file": "street_touchdown.json",
            "graph": {k: td["graph"][k] for k in ("source", "commit", "nodes", "links")},
            "success": {k: v["success"] for k, v in td["results"].items()},
        }  # fmt: skip
    else:
        result["touchdown_graph"] = {"skipped": TOUCHDOWN_SKIPPED}
        con.print(TOUCHDOWN_SKIPPED)
    (out_dir / "street.json").write_text(json.dumps(result, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    (out_dir / "street.md").write_text(_markdown(result, names), encoding="utf-8")
    con.print(f"wrote {out_dir / 'street.md'} and street.json in {timings['total_s']:.0f} s")
    return 0


def _checkpoint_lines(ck: dict[str, Any] | None) -> list[str]:
    """The markdown's sentence on where the trained agents' checkpoints are (and which were reused)."""
    if not ck:
        return []
    text = f"Trained agents' checkpoints (`lingonav evaluate --agent PATH.pt --task street`): `{ck['dir']}`"
    if ck["reused"]:
        text += f"; {len(ck['reused'])} loaded from `{ck['reused_from']}` (trained with the same settings, not retrained)"
    return [text + f"; {len(ck['trained'])} trained in this run.", ""]


def _epochs_lines(res: dict[str, Any]) -> list[str]:
    """The markdown's sentence on the training budget: this run's epoch cap against the seed's,
    and what the seed's would cost here (:func:`estimate_default_time`)."""
    o = res["options"]
    est = res.get("timings", {}).get("default_estimate", {}).get("cpu", {}).get("at_the_seeds_epochs")
    if o["epochs"] >= SEED_EPOCHS or est is None:
        return []
    return [f"Training budget: at most {o['epochs']} epochs per agent, not the seed's {SEED_EPOCHS} (the default's cap is "
            f"{DEFAULTS['epochs']}: what the default size fits in 90 minutes on 2 cores); `--epochs {SEED_EPOCHS}` at the default size would take about "
            f"{est['total_s_with_workers'] / 3600:.1f} h here (estimated from this run). The curves (`street_curves.png`) "
            "show how far each training got.", ""]  # fmt: skip


def _markdown(res: dict[str, Any], names: list[str]) -> str:
    o = res["options"]
    st, rs, fd, ab, pc = res["stats"], res["results"], res["findings"], res["ablation"], res["pattern_coverage"]
    lines = [
        "# Street route following (`lingonav bench street`)",
        "",
        f"Size **{res['size']}**. Command: `{res['command']}`. Wall time {res['timings']['total_s'] / 60:.1f} min on this "
        f"machine (2 shared CPU cores; torch threads {o['threads']}). Intervals: {res['intervals']}.",
        "",
        *([f"**A reduced run.** The default size ({', '.join(f'{k.replace(chr(95), chr(45))} {v}' for k, v in res['defaults'].items())}, "
           "and the cross-city matrix) has not been run for these numbers; what holds below holds "
           "at this size only.", ""] if res["size"] != "default" else []),
        *_epochs_lines(res),
        *_checkpoint_lines(res.get("checkpoints")),
        "Every agent runs through `lingonav.tasks.loop.run_episodes` on `StreetTaskBatch` and sees only its observations "
        "(instruction text, 8-view panorama features, compass, candidate headings/distances/view features); the expert is "
        "privileged (it reads the route) and marked so. Seq2seq: bi-LSTM 2x128 encoder over 128-d word embeddings, LSTM "
        "decoder with previous-action embedding and attention-pooled panorama, instruction attention, bilinear direction "
        f"scores; {o.get('optimizer', 'sgd').upper()} lr {o['lr']}" + (f", momentum {o['momentum']}" if o.get("optimizer", "sgd") == "sgd" else "") + f", batch {o['batch_size']} (bucketed by instruction length), at most "
        f"{o['epochs']} epochs, stopping after {o.get('patience', 0)} epochs without a better dev success or a dev loss "
        f"{o.get('min_delta', 0) * 100:g}% lower (0: never), the epoch chosen "
        "on the dev region's success; teacher forcing for training, student forcing (greedy) for evaluation, at most 80 actions, "
        "an episode cut off at 80 scored where it stands. Instruction-blind seq2seq: the same model and training with one "
        "padding token instead of the instruction. Directions program: parses the directions into maneuvers and executes "
        "them with junction counting and odometry from the candidates; trained on nothing.",
        "",
        "## Cities and routes",
        "",
        "| city | regions | points | intersections | routes (train/dev/test) | vocabulary | tokens (mean, min-max) | path steps | path metres | signs per view |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for n in names:
        s = st[n]
        lines.append(
            f"| {n} | {s['regions']} | {s['points']} | {s['intersections']} | {s['train_routes']}/{s['dev_routes']}/{s['test_routes']} | "
            f"{s['vocabulary']} | {s['instruction_tokens_mean']:.1f} ({s['instruction_tokens_min']}-{s['instruction_tokens_max']}) | "
            f"{s['path_steps_mean']:.1f} ± {s['path_steps_std']:.1f} | {s['path_metres_mean']:.0f} ± {s['path_metres_std']:.0f} | {s['signs_per_view']:.2f} |"
        )
    lines += ["", "## Instruction patterns (issue 18 item 1)", ""]
    styles = sorted(pc["styles"], key=lambda k: k != "google")  # the JSON's keys are sorted: fix the order here
    for style in styles:
        p = pc["styles"][style]
        lines.append(
            f"- **{style}**: {p['instructions']} instructions, {p['tokens_per_instruction']:.1f} tokens each (the seed's Google "
            f"Directions: {pc['seed_tokens_per_instruction']}); {p['target_patterns_generated']}/{p['target_patterns_total']} of the "
            f"target patterns generated; {p['sentences_in_target_patterns'] * 100:.0f}% of its sentences are in one; distances "
            f"{p['distance_units'] or 'in m only (classic)'}."
        )
    first = pc["styles"][styles[0]]
    lines += ["", "| target pattern | " + " | ".join(f"{s} sentences (%)" for s in styles) + " |",
              "|---|" + "---|" * len(styles)]  # fmt: skip
    for label in TARGET_PATTERNS:
        cells = [f"{pc['styles'][s]['target_patterns'][label]['sentences']} ({pc['styles'][s]['target_patterns'][label]['fraction'] * 100:.1f})" for s in styles]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    google = pc["styles"].get("google", first)
    missing = [label for label, v in google["target_patterns"].items() if not v["generated"]]
    lines += ["", "No real Google-Maps text is available offline, so coverage is of the patterns the issue lists, not of a "
              f"sample of real sentences. Not generated by the google style in this run: {', '.join(missing) or 'none'}. In the procedural cities a "
              "street keeps its name straight on and changes it only at a turn, so \"Turn left to stay on\" and \"Continue "
              "onto\" (which the generator would write for a name change straight on) do not arise; U-turns are rare on shortest routes.", ""]
    lines += ["## Agents per city (test regions)", "",
              "| city | agent | success % | oracle success % | SPD hops | nDTW % | error distance m | TC % | SED % | SPL % | TF action accuracy % |",
              "|---|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for n in names:
        for label in sorted(rs[n], key=lambda k: AGENT_ORDER.index(k) if k in AGENT_ORDER else len(AGENT_ORDER)):
            row = rs[n][label]
            acc = _fmt(row["action_accuracy"]) if "action_accuracy" in row else "-"
            lines.append(
                f"| {n} | {label} | {_fmt(row['success'])} | {_fmt(row['oracle_success'])} | {_fmt(row['spd'], False, 1)} | "
                f"{_fmt(row['ndtw'])} | {_fmt(row['error_distance'], False, 0)} | {_fmt(row['tc'])} | {_fmt(row['sed'])} | "
                f"{_fmt(row['spl'])} | {acc} |"
            )
    lines += ["", "## Findings", ""]
    for n, f in fd["seq2seq_vs_instruction_blind"].items():
        lines.append(
            f"- {n}: seq2seq minus instruction-blind success {_fmt(f['success_difference'])} pp (**{f['success_verdict']}**), "
            f"SPD {_fmt(f['spd_difference'], False, 2)} hops (lower is better: **{f['spd_verdict']}**)."
        )
    m = fd["seq2seq_beats_blind_on_most_cities"]
    lines.append(f"- The learned seq2seq beats the instruction-blind one (SR or SPD interval clear of 0) on {m['cities']}/{m['of']} "
                 f"cities: **{'holds' if m['holds'] else 'does not hold'}**. Training curves: `street_curves.png`.")  # fmt: skip
    lines += _training_lines(res, names)
    for n in names:
        g, p = fd["program_success_goal_50"][n], fd["program_vs_seq2seq"][n]
        lines.append(f"- {n}: directions program success {_fmt(g['success'])}% vs the 50% goal: **{g['verdict']}**; minus "
                     f"seq2seq {_fmt(p['success_difference'])} pp: **{p['verdict']}**.")  # fmt: skip
    for who, by_city in fd.get("instruction_parts", {}).items():
        for n, v in by_city.items():
            lines.append(f"- {who}, {n}: orientation added to the route: **{v['+ orientation']}**; goal description added: "
                         f"**{v['+ goal description']}** (paired success difference against route only; seed 001 recommends both).")  # fmt: skip
    lines += ["", "## Instruction-part ablation (success %)", ""]
    for who, by_city in ab.items():
        for n, rows in by_city.items():
            lines += [f"**{who}, {n}**", "", "| instruction | success % | minus route only (pp) |", "|---|---|---|"]
            for label in [k for k in PART_VARIANTS if k in rows]:
                row = rows[label]
                lines.append(f"| {label} | {_fmt(row['success'])} | {_fmt(row['success_minus_route_only'])} |")
            lines.append("")
    mx = res["cross_city"]
    if mx:
        lines += ["## Cross-city matrix (seq2seq; rows: trained on, columns: tested on)", ""]
        for metric in HEATMAP_METRICS:
            lines += [f"**{metric.replace('_', ' ')}** (%), `street_heatmap_{metric}.png`", "",
                      "| source \\ target | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]  # fmt: skip
            for s in names:
                lines.append(f"| {s} | " + " | ".join(_fmt(mx[s][d][metric]) for d in names) + " |")
            lines.append("")
    lines += ["## Timings", "", "| step | seconds |", "|---|---|"]
    lines += [f"| {k} | {v:.0f} |" for k, v in res["timings"].items() if isinstance(v, (int, float))]
    lines.append("")
    lines += _estimate_lines(res["timings"].get("default_estimate"), res.get("machine", {}))
    return "\n".join(lines)


def _training_lines(res: dict[str, Any], names: list[str]) -> list[str]:
    """Per city, what training reached (the "why" behind the seq2seq-vs-blind finding): epochs
    run and chosen, why training ended, the best dev success, and the test teacher-forced
    accuracy of seq2seq, instruction-blind and go-straight (the language-blind prior)."""
    o, rs, logs = res["options"], res["results"], res["training_logs"]
    lines = []
    for n in names:
        parts = []
        for who, label in (("seq2seq", "seq2seq"), ("seq2seq_blind", "instruction-blind")):
            log = logs[n][who]
            ended = "the epoch cap" if len(log) >= o["epochs"] else f"{o.get('patience', 0)} epochs without progress"
            best_dev = max((r.get("dev_success", 0.0) for r in log), default=0.0)
            parts.append(f"{label} {len(log)} epochs (ended by {ended}; chose {logs[n]['best_epoch'][who]}; best dev success "
                         f"{best_dev * 100:.1f}%)")  # fmt: skip
        a, b = rs[n]["seq2seq"]["action_accuracy"], rs[n]["instruction-blind seq2seq"]["action_accuracy"]
        g = rs[n]["go straight, stop at mean length"]["action_accuracy"]
        reads = ("the seq2seq's interval lies above the blind one's" if a["lo"] > b["hi"] else
                 "the seq2seq's and the blind one's intervals overlap: at this accuracy the seq2seq is not shown to read "
                 "more than the language-blind prior (both above go straight's, the prior they share)")  # fmt: skip
        lines.append(f"- {n} training: " + "; ".join(parts) + f". Test teacher-forced accuracy: seq2seq {_fmt(a)}%, "
                     f"instruction-blind {_fmt(b)}%, go straight {_fmt(g)}% ({reads}).")  # fmt: skip
    return lines


def _estimate_lines(both: dict[str, Any] | None, machine: dict[str, Any]) -> list[str]:
    """The markdown's estimate of the default run's time (:func:`estimate_default_time`): the
    CPU-second one in a table, the wall-second one's totals beside it."""
    if not both:
        return []
    est, wall = both["cpu"], both["wall"]
    load = machine.get("load_avg_start")
    lines = ["## Estimated time of the default run", "",
             f"Extrapolated from {est['basis']} (`estimate_default_time`), in CPU seconds of the process (what the run "
             "takes on an otherwise idle machine)"
             + (f"; this machine's load average was {load[0]:.1f} on {machine.get('cpu_count')} cores at the start" if load else "")
             + f". Training costs {est['seconds_per_route_epoch']['seq2seq'] * 1000:.1f} ms per (route, epoch) for the "
             f"seq2seq and {est['seconds_per_route_epoch']['seq2seq_blind'] * 1000:.1f} ms for the instruction-blind one; the "
             "epochs per training of the default run are known only once it has run (early stopping), so one column per count. "
             f"From this run's wall seconds instead: {wall['at_this_runs_mean_epochs']['total_s'] / 60:.0f} and "
             f"{wall['at_the_epoch_cap']['total_s'] / 60:.0f} min.", "",
             f"| stage | at this run's mean epochs | at the default's {DEFAULTS['epochs']}-epoch cap | at the seed's "
             f"{SEED_EPOCHS} epochs |", "|---|---|---|---|"]  # fmt: skip
    cols = [est[k] for k in ("at_this_runs_mean_epochs", "at_the_epoch_cap", "at_the_seeds_epochs") if k in est]
    for k, v in est["fixed_stages_s"].items():
        cell = "not measured (run without it)" if v is None else f"{v / 60:.1f} min"
        lines.append(f"| {k[:-2].replace('_', ' ')} | " + " | ".join(cell for _ in cols) + " |")
    for k in ("train_seq2seq_s", "train_blind_s", "dev_evaluation_s"):
        lines.append(f"| {k[:-2].replace('_', ' ')} | " + " | ".join(f"{c[k] / 60:.1f} min" for c in cols) + " |")
    lines.append("| epochs per training | " + " | ".join(f"{c['epochs_per_training']:.1f}" for c in cols) + " |")
    lines += ["| **total, one job at a time** | " + " | ".join(f"**{c['total_s'] / 60:.0f} min**" for c in cols) + " |",
              f"| **total, {est['workers']} jobs side by side (`--workers`, default: the cores)** | "
              + " | ".join(f"**{c['total_s_with_workers'] / 60:.0f} min**" for c in cols) + " |",
              "| (`--ablation` would add, one job at a time) | "
              + " | ".join(f"{c.get('not_in_total_with_ablation_s', 0.0) / 60:.0f} min" for c in cols) + " |", ""]  # fmt: skip
    return lines


# --------------------------------------------------------------------------------------------
# The real Touchdown graph (issue 18 item 6)
# --------------------------------------------------------------------------------------------
TOUCHDOWN_SKIPPED = ("Touchdown-graph part skipped: no --touchdown-graph DIR given (a folder with the real nodes.txt and "
                     "links.txt, e.g. the graph/ folder of github.com/lil-lab/touchdown); nothing is downloaded at run time")  # fmt: skip
#: What each agent of the Touchdown table reads (the real graph has no imagery: panorama and
#: candidate view features are zeros there).
TOUCHDOWN_OBSERVATIONS = {
    "seq2seq (no views)": "instruction_text, compass, candidate_heading, candidate_mask (panorama and candidate_features are "
                          "zeros on this graph: no imagery)",
    "instruction-blind seq2seq (no views)": "compass, candidate_heading, candidate_mask (one padding token instead of the "
                                            "instruction; zero views)",
    "go straight, stop at mean length": "candidate_heading, candidate_mask (the candidate nearest ahead; stops after the dev routes' mean moves)",
    "random walk": "candidate_mask (a uniformly random candidate; STOP with probability 1 / the dev routes' mean moves)",
    "directions program": "instruction_text, compass (the first heading), candidate_heading (turn classes, and intersections "
                          "counted where at least two ways lead on besides back), candidate_distance (odometry); panorama "
                          "(shop signs) unused: the directions name no shop and the views are zeros",
    "expert (privileged)": "the batch's reference route and goal distances (privileged: the ceiling)",
}  # fmt: skip
TOUCHDOWN_AGENT_ORDER = ("seq2seq (no views)", "instruction-blind seq2seq (no views)", "go straight, stop at mean length",
                         "random walk", "directions program", "expert (privileged)")  # fmt: skip


def _touchdown_files(directory: str) -> tuple[Path, Path]:
    d = Path(directory)
    for base in (d, d / "graph"):
        if (base / "nodes.txt").is_file() and (base / "links.txt").is_file():
            return base / "nodes.txt", base / "links.txt"
    raise OptionError("--touchdown-graph", f"{d} has no nodes.txt and links.txt (nor graph/nodes.txt and graph/links.txt)")


def run_touchdown(args: argparse.Namespace) -> dict[str, Any]:
    """The agents on the real Touchdown graph: routes sampled there with directions without
    street names, every agent through :func:`lingonav.tasks.loop.run_episodes` on
    :class:`~lingonav.tasks.street.StreetTaskBatch`; writes ``street_touchdown.json`` / ``.md``
    into ``args.out`` and returns the JSON's content.

    Routes: ``--touchdown-routes`` test routes (seed ``seed + 1``) and 100 dev routes (seed
    ``seed + 2``: the baselines' stop length; the program agent was developed on routes of seed
    0), 25-45 moves, by :func:`~lingonav.datasets.formats.touchdown.sample_touchdown_routes`.
    Every route is replayed under Touchdown's own rules (GraphSim's heading mode,
    ``heading_rule="touchdown"``, with :func:`~lingonav.datasets.formats.touchdown.touchdown_actions`)
    and must reach its goal. The agents move in GraphSim's candidate mode, whose candidate
    headings on this graph are the links file's headings.
    """
    import hashlib

    from lingonav.agents.baselines import ExpertAgent
    from lingonav.agents.street_agents import (
        DirectionsProgramAgent,
        GoStraightAgent,
        RandomWalkAgent,
    )
    from lingonav.datasets.formats.touchdown import (
        TOUCHDOWN_ACTIONS,
        graph_summary,
        load_touchdown_graph,
        sample_touchdown_routes,
        touchdown_actions,
    )
    from lingonav.language.speaker import instruction_stats
    from lingonav.sim.graph_sim import GraphSim
    from lingonav.tasks.loop import describe_agent, run_episodes
    from lingonav.tasks.street import (
        FeatureTable,
        StreetConfig,
        StreetScene,
        StreetTaskBatch,
    )
    from lingonav.training.street_trainer import (
        TrainedStreetAgent,
        seq2seq_teacher_forced_accuracy,
        teacher_forced_accuracy,
    )
    from lingonav.ui import console

    con = console()
    if args.touchdown_routes < 10:
        raise OptionError("--touchdown-routes", f"needs at least 10 routes, got {args.touchdown_routes}")
    t_start = time.perf_counter()
    timings: dict[str, float] = {}
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    nodes_path, links_path = _touchdown_files(args.touchdown_graph)
    t0 = time.perf_counter()
    graph = load_touchdown_graph(nodes_path, links_path)
    timings["load_graph_s"] = time.perf_counter() - t0
    summary = graph_summary(graph)
    sha = {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in (nodes_path, links_path)}
    con.print(f"Touchdown graph: {summary['nodes']} nodes, {summary['links']} links from {nodes_path.parent}")

    t0 = time.perf_counter()
    scene = "touchdown"
    test_eps = sample_touchdown_routes(graph, args.touchdown_routes, args.seed + 1, scene_id=scene, split="test")
    dev_eps = sample_touchdown_routes(graph, 100, args.seed + 2, scene_id=scene, split="dev")
    timings["sample_routes_s"] = time.perf_counter() - t0
    # Touchdown's own rules walk every route (heading mode, the links file's headings).
    t0 = time.perf_counter()
    sim = GraphSim(graph, 1, action_mode="heading", heading_rule="touchdown")
    n_actions, replayed = [], 0
    for e in test_eps:
        acts = touchdown_actions(graph, e.path, e.start_heading)
        n_actions.append(len(acts))
        sim.reset([e.start_node], np.array([e.start_heading]))
        for a in acts:
            sim.step(np.array([TOUCHDOWN_ACTIONS[a]]))
        replayed += int(sim.node_ids[0] == e.path[-1] and bool(sim.done[0]))
    timings["touchdown_replay_s"] = time.perf_counter() - t0
    moves = np.array([len(e.path) - 1 for e in test_eps])
    metres = np.array([e.distance for e in test_eps])
    dev_moves = float(np.mean([len(e.path) - 1 for e in dev_eps]))
    texts = [e.instruction for e in test_eps]
    ist = instruction_stats(texts)
    patterns = pattern_report({"unnamed": texts})["styles"]["unnamed"]
    imperial = np.array([(" ft," in t or " mi," in t) for t in texts])
    routes = {
        "test_routes": len(test_eps), "test_seed": args.seed + 1, "dev_routes": len(dev_eps), "dev_seed": args.seed + 2,
        "moves_range": [25, 45], "moves_mean": float(moves.mean()), "moves_std": float(moves.std()),
        "metres_mean": float(metres.mean()), "metres_std": float(metres.std()), "dev_moves_mean": dev_moves,
        "touchdown_actions_mean": float(np.mean(n_actions)), "touchdown_actions_std": float(np.std(n_actions)),
        "touchdown_replay_reached_goal": replayed, "imperial_fraction": float(imperial.mean()),
        "instruction_tokens_mean": ist["mean_length"], "instruction_tokens_min": ist["min_length"],
        "instruction_tokens_max": ist["max_length"], "vocabulary": ist["vocabulary"],
        "patterns": patterns["patterns"], "distance_units": patterns["distance_units"],
        "example_instructions": texts[:3],
    }  # fmt: skip
    if replayed != len(test_eps):
        raise RuntimeError(f"Touchdown's rules reached the goal on {replayed} of {len(test_eps)} sampled routes")
    for k, e in enumerate(dev_eps):
        e.episode_id = f"{scene}_dev_{k:05d}"  # apart from the test routes' ids

    # The seq2seq without views: trained on routes of this graph (seed + 3; none with a test
    # route's start and goal), the dev routes for model selection and early stopping.
    trained: dict[str, Any] = {}
    s2s_info: dict[str, Any] = {"run": False, "reason": "--no-touchdown-seq2seq"}
    scenes = {scene: StreetScene(scene, graph)}
    table = FeatureTable.zeros(scenes)
    if not args.no_touchdown_seq2seq:
        t0 = time.perf_counter()
        pairs = {(e.path[0], e.path[-1]) for e in test_eps}
        pool = sample_touchdown_routes(graph, args.touchdown_train_routes + 20, args.seed + 3, scene_id=scene, split="train")
        train_eps = [e for e in pool if (e.path[0], e.path[-1]) not in pairs][: args.touchdown_train_routes]
        for k, e in enumerate(train_eps):
            e.episode_id = f"{scene}_train_{k:05d}"
        timings["sample_train_routes_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        jobs = [{"city": scene, "label": f"touchdown {label}", "name": f"touchdown_{'blind' if blind else 'seq2seq'}.pt",
                 "settings": {}, "config": _train_config(args, PART_VARIANTS["all"], blind), "row": label}
                for label, blind in (("seq2seq (no views)", False), ("instruction-blind seq2seq (no views)", True))]  # fmt: skip
        _TRAIN_CONTEXT.update(regions={scene: [scenes[scene]]}, train_eps={scene: train_eps}, dev_eps={scene: dev_eps},
                              tables={scene: table}, tensorboard=None)  # fmt: skip
        try:
            with Executor("local", workers=max(1, min(args.workers, len(jobs)))) as ex:
                outs = ex.map(_train_job, jobs)
        finally:
            _TRAIN_CONTEXT.clear()
        for job, out_j in zip(jobs, outs):
            trained[job["row"]] = TrainedStreetAgent.from_checkpoint(out_j["checkpoint"])
            timings[f"train_{job['name'][10:-3]}_s"] = out_j["wall_s"]
        timings["train_all_s"] = time.perf_counter() - t0
        s2s_info = {
            "run": True, "train_routes": len(train_eps), "train_seed": args.seed + 3,
            "views": "none: the released graph has no imagery, so the panorama and candidate view features are zeros "
                     "(FeatureTable.zeros); the model reads the instruction, the candidates' relative and absolute headings "
                     "and its previous action",
            "training": {k: {"log": a.log, "best_epoch": a.best_epoch, "epochs_run": len(a.log)} for k, a in trained.items()},
        }  # fmt: skip

    # Agents: the metric rows of the routes' reference nodes are shared by every agent, so
    # evaluate chunk by chunk with a cache that holds a chunk's rows.
    graph.lazy_cache_size = max(graph.lazy_cache_size, 1500)
    agents = {
        **{label: a.policy() for label, a in trained.items()},
        "go straight, stop at mean length": GoStraightAgent(int(round(dev_moves))),
        "random walk": RandomWalkAgent(args.seed, 1.0 / dev_moves),
        "directions program": DirectionsProgramAgent(),
        "expert (privileged)": ExpertAgent(),
    }
    cfg = StreetConfig()
    batches = {k: StreetTaskBatch({scene: StreetScene(scene, graph)}, 12, cfg) for k in agents}
    per: dict[str, list[dict[str, Any]]] = {k: [{} for _ in test_eps] for k in agents}
    order = {e.episode_id: i for i, e in enumerate(test_eps)}
    agent_s = dict.fromkeys(agents, 0.0)
    chunk = 12
    for c0 in range(0, len(test_eps), chunk):
        part = test_eps[c0 : c0 + chunk]
        for label, agent in agents.items():
            t0 = time.perf_counter()
            for _, ep, res in run_episodes(batches[label], agent, part):
                assert res is not None
                per[label][order[ep.episode_id]] = res["metrics"]
            agent_s[label] += time.perf_counter() - t0
        if (c0 // chunk) % 5 == 4:
            con.print(f"  {c0 + len(part)}/{len(test_eps)} routes evaluated ({time.perf_counter() - t_start:.0f} s)")
    for label, sec in agent_s.items():
        timings[f"evaluate_{label.split(',')[0].replace(' ', '_').replace('(', '').replace(')', '')}_s"] = sec
    results: dict[str, Any] = {}
    values: dict[str, dict[str, np.ndarray]] = {}
    for label in agents:
        values[label] = {k: np.array([m[k] for m in per[label]], dtype=float) for k in ROW_METRICS}
        row = _summ(values[label], args.seed)
        row["agent"] = describe_agent(agents[label])
        row["observations"] = TOUCHDOWN_OBSERVATIONS[label]
        results[label] = row
    results["go straight, stop at mean length"]["moves"] = int(round(dev_moves))
    # Teacher-forced action accuracy of the seq2seq agents and of go-straight (the prior they must beat).
    t0 = time.perf_counter()
    if trained:
        for label, a in trained.items():
            acc = seq2seq_teacher_forced_accuracy(a, scenes, test_eps, table)
            values[label]["action_accuracy"] = acc
            results[label]["action_accuracy"] = _summ({"action_accuracy": acc}, args.seed)["action_accuracy"]
        label = "go straight, stop at mean length"
        acc = teacher_forced_accuracy(agents[label], scenes, test_eps, cfg, batch_size=12)
        values[label]["action_accuracy"] = acc
        results[label]["action_accuracy"] = _summ({"action_accuracy": acc}, args.seed)["action_accuracy"]
        timings["teacher_forced_accuracy_s"] = time.perf_counter() - t0
    prog = values["directions program"]
    by_units = {
        u: _summ({"success": prog["success"][mask]}, args.seed)["success"] | {"routes": int(mask.sum())}
        for u, mask in (("metric", ~imperial), ("imperial", imperial)) if mask.any()
    }  # fmt: skip
    findings: dict[str, Any] = {}
    for other in ("random walk", "go straight, stop at mean length"):
        d = _diff(prog["success"], values[other]["success"], args.seed)
        findings[f"program_minus_{other.split(',')[0].replace(' ', '_')}_success"] = {"difference": d, "verdict": _verdict(d)}
    s50 = results["directions program"]["success"]
    findings["program_success_goal_50"] = {"success": s50, "verdict": "holds" if s50["lo"] > 0.5 else "does not hold" if s50["hi"] < 0.5 else "undecided"}
    if trained:
        a, b = values["seq2seq (no views)"], values["instruction-blind seq2seq (no views)"]
        ds, dd = _diff(a["success"], b["success"], args.seed), _diff(a["spd"], b["spd"], args.seed)
        findings["seq2seq_vs_instruction_blind"] = {
            "success_difference": ds, "success_verdict": _verdict(ds), "spd_difference": dd,
            "spd_verdict": _verdict(dd, better="lower"),
            "holds": _verdict(ds) == "holds" or _verdict(dd, better="lower") == "holds",
        }  # fmt: skip
        dp = _diff(prog["success"], a["success"], args.seed)
        findings["program_minus_seq2seq_success"] = {"difference": dp, "verdict": _verdict(dp)}
    timings["total_s"] = time.perf_counter() - t_start
    opts = {k: v for k, v in vars(args).items() if k not in ("func", "entry", "command")}
    size = args.size or ("default" if all(opts.get(k) == v for k, v in TOUCHDOWN_DEFAULTS.items())
                         and all(opts.get(k) == DEFAULTS[k] for k in ("epochs", "patience")) and not args.no_touchdown_seq2seq
                         else "custom")  # fmt: skip
    out = {
        "benchmark": "street_touchdown",
        "size": size,
        "command": f"lingonav bench street --touchdown-only --touchdown-graph {args.touchdown_graph} --touchdown-routes "
                   f"{args.touchdown_routes} --seed {args.seed}" + (f" --touchdown-commit {args.touchdown_commit}" if args.touchdown_commit else "")
                   + (" --no-touchdown-seq2seq" if args.no_touchdown_seq2seq else
                      f" --touchdown-train-routes {args.touchdown_train_routes} --epochs {args.epochs} --patience {args.patience} "
                      f"--optimizer {args.optimizer} --lr {args.lr}"),
        "options": {k: opts.get(k) for k in ("touchdown_graph", "touchdown_routes", "touchdown_commit", "seed", "touchdown_train_routes",
                                             "no_touchdown_seq2seq", "epochs", "patience", "optimizer", "lr", "momentum", "batch_size")},
        "defaults": TOUCHDOWN_DEFAULTS,
        "machine": {"python": platform.python_version(), "processor": platform.processor() or platform.machine()},
        "intervals": INTERVALS.replace("test episodes", "test routes"),
        "graph": {"source": "github.com/lil-lab/touchdown graph/ (CC BY 4.0)", "commit": args.touchdown_commit,
                  "files": {k: {"sha256": v} for k, v in sha.items()}, **summary},
        "navigation": ("StreetTaskBatch on GraphSim's candidate mode (a move goes to a neighbouring panorama; STOP within "
                       "40 m succeeds, an episode cut off at 80 actions is scored where it stands); candidate headings are "
                       "the links file's headings (Touchdown's); every route is also walked by Touchdown's own "
                       "FORWARD/LEFT/RIGHT rules (GraphSim heading mode, heading_rule='touchdown')"),
        "routes": routes,
        "results": results,
        "directions_program_success_by_units": by_units,
        "findings": findings,
        "seq2seq": s2s_info,
        "timings": timings,
    }  # fmt: skip
    (out_dir / "street_touchdown.json").write_text(json.dumps(out, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    (out_dir / "street_touchdown.md").write_text(_touchdown_markdown(out), encoding="utf-8")
    con.print(f"wrote {out_dir / 'street_touchdown.md'} and street_touchdown.json in {timings['total_s']:.0f} s")
    return out


def _touchdown_markdown(res: dict[str, Any]) -> str:
    g, r, rs, fd = res["graph"], res["routes"], res["results"], res["findings"]
    lp = g["links_per_node"]
    lines = [
        "# Street agents on the real Touchdown graph (`lingonav bench street --touchdown-graph`)",
        "",
        f"Size **{res['size']}**. Command: `{res['command']}`. Wall time {res['timings']['total_s'] / 60:.1f} min on this "
        f"machine (2 shared CPU cores). Intervals: {res['intervals']}.",
        "",
        f"Graph: {g['source']}, commit {g['commit'] or 'not given'}; {g['nodes']:,} panoramas, {g['links']:,} links "
        f"({g['one_way_links']} one-way), {g['strong_components']} strongly connected component(s); links per panorama "
        + ", ".join(f"{k}: {v:,}" for k, v in lp.items())
        + f" ({g['dead_ends']} dead ends, which Touchdown's navigator never enters); median link "
        f"{g['link_length_m']['median']:.1f} m, {g['links_under_0_5m']} links under 0.5 m (panoramas at one spot); extent "
        f"{g['extent_m'][0] / 1000:.1f} x {g['extent_m'][1] / 1000:.1f} km. The graph has no street names, no places and "
        "no imagery here.",
        "",
        f"Navigation: {res['navigation']}.",
        "",
        "## Routes and directions",
        "",
        f"{r['test_routes']} test routes (seed {r['test_seed']}) and {r['dev_routes']} dev routes (seed {r['dev_seed']}; "
        "the baselines' stop length), each the shortest route between panoramas "
        f"{r['moves_range'][0]}-{r['moves_range'][1]} moves apart: {r['moves_mean']:.1f} ± {r['moves_std']:.1f} moves "
        f"(Touchdown's routes: about 35 panoramas), {r['metres_mean']:.0f} ± {r['metres_std']:.0f} m, "
        f"{r['touchdown_actions_mean']:.1f} ± {r['touchdown_actions_std']:.1f} actions under Touchdown's own rules "
        f"(FORWARD/LEFT/RIGHT/STOP), which reach the goal on {r['touchdown_replay_reached_goal']}/{r['test_routes']} routes.",
        "",
        "Directions without street names (`describe_unnamed_route`): bearings, turn classes and intersection counts (an "
        "intersection is a panorama with at least two ways on besides back, what an agent counts from its candidates); "
        f"{r['instruction_tokens_mean']:.1f} tokens per instruction ({r['instruction_tokens_min']}-{r['instruction_tokens_max']}), "
        f"vocabulary {r['vocabulary']}; distances imperial on {r['imperial_fraction'] * 100:.0f}% of routes (drawn per route). "
        "The goal sentence's side is drawn (a bare graph has no places): it carries no information.",
        "",
        "| sentence pattern | sentences |",
        "|---|---|",
        *[f"| {k} | {v} |" for k, v in r["patterns"].items()],
        "",
        "Examples:",
        "",
        *[f"- {t}" for t in r["example_instructions"]],
        "",
        "## Agents (test routes)",
        "",
        "| agent | observations | success % | oracle success % | SPD hops | nDTW % | error distance m | TC % | SED % | SPL % | TF action accuracy % |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for label in [k for k in TOUCHDOWN_AGENT_ORDER if k in rs]:
        row = rs[label]
        acc = _fmt(row["action_accuracy"]) if "action_accuracy" in row else "-"
        lines.append(
            f"| {label} | {row['observations']} | {_fmt(row['success'])} | {_fmt(row['oracle_success'])} | "
            f"{_fmt(row['spd'], False, 1)} | {_fmt(row['ndtw'])} | {_fmt(row['error_distance'], False, 0)} | {_fmt(row['tc'])} | "
            f"{_fmt(row['sed'])} | {_fmt(row['spl'])} | {acc} |"
        )
    lines += ["", "## Findings", ""]
    if "seq2seq_vs_instruction_blind" in fd:
        f = fd["seq2seq_vs_instruction_blind"]
        lines.append(f"- Seq2seq (no views) minus instruction-blind, success: {_fmt(f['success_difference'])} pp "
                     f"(**{f['success_verdict']}**); SPD {_fmt(f['spd_difference'], False, 2)} hops (lower is better: "
                     f"**{f['spd_verdict']}**).")  # fmt: skip
        f = fd["program_minus_seq2seq_success"]
        lines.append(f"- Directions program minus seq2seq (no views), success: {_fmt(f['difference'])} pp: **{f['verdict']}**.")
    for key, label in (("program_minus_random_walk_success", "random walk"), ("program_minus_go_straight_success", "go straight")):
        f = fd[key]
        lines.append(f"- Directions program minus {label}, success: {_fmt(f['difference'])} pp (paired over routes): **{f['verdict']}**.")
    g50 = fd["program_success_goal_50"]
    lines.append(f"- Directions program success {_fmt(g50['success'])}% against the issue's 50% goal: **{g50['verdict']}**.")
    bu = res["directions_program_success_by_units"]
    lines.append("- Directions program success by distance units: " + "; ".join(
        f"{u} {_fmt(v)}% ({v['routes']} routes)" for u, v in bu.items()) + ". Imperial distances are coarser (\"0.2 mi\" "
        "stands for 241-402 m, wider than the 40 m success radius), so the stop is less certain there.")  # fmt: skip
    s2s = res["seq2seq"]
    if s2s["run"]:
        tr = s2s["training"]
        lines += ["", f"Seq2seq (no views): the bench's seq2seq (the same model, training and dev early stopping as on the "
                  f"procedural cities) trained on {s2s['train_routes']} routes of this graph (seed {s2s['train_seed']}; none with "
                  "a test route's start and goal; Touchdown's own splits are routes of one graph too), the dev routes choosing "
                  f"the epoch. Views: {s2s['views']}. Epochs run (chosen): "
                  + ", ".join(f"{k} {v['epochs_run']} ({v['best_epoch']})" for k, v in tr.items()) + "."]  # fmt: skip
    else:
        lines += ["", f"Seq2seq: not run ({s2s['reason']})."]
    lines += ["",
              "The directions-program agent is trained on nothing; its rules were developed on the procedural cities and on "
              "routes of seed 0 of this graph (not the test seed).", "",
              "## Timings", "",
              "Agents run chunk by chunk (12 routes), go straight first: the metrics' shortest-path rows of the reference "
              "routes, shared by every agent, are computed during its turn and counted in its time.", "",
              "| step | seconds |", "|---|---|"]  # fmt: skip
    lines += [f"| {k} | {v:.0f} |" for k, v in res["timings"].items()]
    lines.append("")
    return "\n".join(lines)
