"""``lingonav bench street``: procedural cities, trivial baselines, the seq2seq agent, the
directions-program agent, instruction patterns, the cross-city matrix and the part ablation.

What a run does (every number in the outputs comes from it):

1. builds ``--cities`` cities (the :data:`~lingonav.world.city.CITY_STYLES`), ``--regions``
   regions each (10: 7 train, 1 dev, 2 test), renders and encodes every (node, view);
2. samples ``--train-routes`` / ``--dev-routes`` / ``--test-routes`` routes per train / dev /
   test region with ``--style`` instructions (``google`` by default: Google-Maps-style
   directions); writes per-city statistics and the instruction-pattern distribution of both
   styles (``pattern_coverage``: which of the directions patterns of issue 18 the generator
   emits, how often, and the mean tokens per instruction beside the seed's 27.6);
3. per city, trains the seq2seq agent (teacher forcing, SGD, the epoch chosen on the dev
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
   seq2seq on the first city unless ``--no-ablation``); a finding whose interval contains 0 is
   reported as undecided;
5. the cross-city matrix of the seq2seq agents (unless ``--no-cross-city``).

Outputs in ``--out`` (default ``benchmarks/results``): ``street.md``, ``street.json``
(``size`` and every option recorded), ``street_heatmap_{success,action_accuracy}.png``,
``street_curves.png``, ``street_stats.png``. Intervals are 95%: Wilson score intervals for
the rates (success, oracle success, TC), percentile bootstrap over test episodes for the
other metrics and for the paired differences (:func:`lingonav.metrics.core.summarize_many`,
:func:`~lingonav.metrics.core.paired_difference`; the test episodes of a city share two
regions, so the intervals treat routes as the unit).
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from collections import Counter
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from lingonav.errors import OptionError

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
#: Defaults of the full run; any other value makes the run's "size" "custom" (or the --size label).
DEFAULTS = {"cities": 4, "regions": 10, "train_routes": 250, "dev_routes": 100, "test_routes": 200, "epochs": 6,
            "region_size": 1000.0}  # fmt: skip


def configure(parser: argparse.ArgumentParser) -> None:
    d = DEFAULTS
    parser.add_argument("--cities", type=int, default=d["cities"], help="number of cities (styles), 1-4 (default 4)")
    parser.add_argument("--regions", type=int, default=d["regions"], help="regions per city (default 10: 7 train, 1 dev, 2 test)")
    parser.add_argument("--train-routes", type=int, default=d["train_routes"], help="routes per train region (default 250: 1,750 per city)")
    parser.add_argument("--dev-routes", type=int, default=d["dev_routes"], help="routes of the dev region (model selection; default 100)")
    parser.add_argument("--test-routes", type=int, default=d["test_routes"], help="routes per test region (default 200)")
    parser.add_argument("--epochs", type=int, default=d["epochs"], help="training epochs per agent (default 6)")
    parser.add_argument("--region-size", type=float, default=d["region_size"], help="region side in metres (default 1000)")
    parser.add_argument("--style", default="google", choices=("google", "classic"), help="instruction style (default google)")
    parser.add_argument("--batch-size", type=int, default=32)
    parser.add_argument("--lr", type=float, default=0.001, help="SGD learning rate (default 0.001)")
    parser.add_argument("--momentum", type=float, default=0.9, help="SGD momentum (default 0.9)")
    parser.add_argument("--threads", type=int, default=1, help="torch.set_num_threads (default 1)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--size", default=None, help="a label for the run's size recorded in the JSON (default: 'default' or 'custom')")
    parser.add_argument("--no-ablation", action="store_true", help="skip the seq2seq instruction-part ablation (3 more trainings)")
    parser.add_argument("--no-cross-city", action="store_true", help="skip the cross-city matrix")
    parser.add_argument("--out", default="benchmarks/results", help="output folder (default benchmarks/results)")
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


def run(args: argparse.Namespace) -> int:
    if not args.region_size >= 300.0:
        raise OptionError("--region-size", f"must be at least 300 m (routes are 200-1400 m long), got {args.region_size}")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from lingonav.agents.baselines import ExpertAgent
    from lingonav.agents.street_agents import (
        DirectionsProgramAgent,
        GoStraightAgent,
        RandomWalkAgent,
    )
    from lingonav.language.speaker import instruction_stats, tokenize
    from lingonav.tasks.loop import describe_agent
    from lingonav.tasks.street import (
        FeatureTable,
        StreetConfig,
        sample_routes,
        view_features,
    )
    from lingonav.training.street_trainer import (
        StreetTrainConfig,
        evaluate_street_agent,
        mean_route_steps,
        teacher_forced_accuracy,
        train_street_agent,
    )
    from lingonav.ui import console
    from lingonav.world.city import CITY_STYLES, City, generate_region

    con = console()
    if not 1 <= args.cities <= len(CITY_STYLES):
        raise OptionError("--cities", f"must be in 1..{len(CITY_STYLES)}, got {args.cities}")
    if args.regions < 10:
        raise OptionError("--regions", "needs at least 10 regions (7 train, 1 dev, 2 test)")
    t_start = time.perf_counter()
    timings: dict[str, float] = {}
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    opts = {k: v for k, v in vars(args).items() if k not in ("func", "entry", "command")}
    size = args.size or ("default" if all(opts[k] == v for k, v in DEFAULTS.items()) else "custom")

    # 1-2. Cities, features, routes.
    t0 = time.perf_counter()
    names = list(CITY_STYLES)[: args.cities]
    cities = {}
    for k, n in enumerate(names):
        style = replace(CITY_STYLES[n], size=float(args.region_size))
        cities[n] = City(n, style, args.seed + k, [generate_region(style, args.seed + k, i) for i in range(args.regions)])
    timings["generate_cities_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    tables = {n: FeatureTable(c.regions) for n, c in cities.items()}
    timings["render_features_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    train_eps, dev_eps, test_eps, classic_texts = {}, {}, {}, []
    for n, c in cities.items():
        train_eps[n] = [e for r in c.split("train") for e in sample_routes(r, args.train_routes, args.seed, style=args.style)]
        dev_eps[n] = [e for r in c.split("dev") for e in sample_routes(r, args.dev_routes, args.seed + 2, style=args.style)]
        test_eps[n] = [e for r in c.split("test") for e in sample_routes(r, args.test_routes, args.seed + 1, style=args.style)]
        other = "classic" if args.style == "google" else "google"
        classic_texts += [e.instruction for r in c.split("test") for e in sample_routes(r, args.test_routes, args.seed + 1, style=other)]
    timings["sample_routes_s"] = time.perf_counter() - t0
    con.print(f"cities built in {time.perf_counter() - t_start:.0f} s")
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

    street_cfg = StreetConfig()

    def evaluate(agent: Any, city: str, tf: bool, cfg: StreetConfig = street_cfg) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        regions = {r.id: r for r in cities[city].regions}
        per = evaluate_street_agent(agent, regions, test_eps[city], cfg)
        values = {k: np.array([m[k] for m in per], dtype=float) for k in ROW_METRICS}
        if tf:
            values["action_accuracy"] = teacher_forced_accuracy(agent, regions, test_eps[city], cfg)
        row = _summ(values, args.seed)
        row["agent"] = describe_agent(agent)
        return row, values

    def train(city: str, parts: tuple[str, ...], blind: bool) -> Any:
        cfg = StreetTrainConfig(
            epochs=args.epochs, batch_size=args.batch_size, learning_rate=args.lr, momentum=args.momentum,
            seed=args.seed, threads=args.threads, parts=parts, blind=blind,
        )  # fmt: skip
        t = time.perf_counter()
        label = f"{city} {'blind' if blind else '+'.join(parts)}"
        agent = train_street_agent(
            cities[city].regions, train_eps[city], tables[city], cfg, dev_episodes=dev_eps[city],
            log_fn=lambda row: con.print(f"  [{label}] " + ", ".join(f"{k} {v:.3f}" for k, v in row.items()), markup=False),
        )  # fmt: skip
        timings[f"train_{label.replace(' ', '_')}_s"] = time.perf_counter() - t
        return agent

    # 3. Per city: train, evaluate every agent.
    results: dict[str, dict[str, Any]] = {}
    values: dict[str, dict[str, dict[str, np.ndarray]]] = {}
    models: dict[str, Any] = {}
    training_logs: dict[str, Any] = {}
    for n in names:
        t = time.perf_counter()
        learned = train(n, PART_VARIANTS["all"], blind=False)
        blind = train(n, PART_VARIANTS["all"], blind=True)
        models[n] = learned
        training_logs[n] = {"seq2seq": learned.log, "seq2seq_blind": blind.log,
                            "best_epoch": {"seq2seq": learned.best_epoch, "seq2seq_blind": blind.best_epoch}}  # fmt: skip
        moves = mean_route_steps(train_eps[n])
        agents = {
            "seq2seq": (learned.policy(), True),
            "instruction-blind seq2seq": (blind.policy(), True),
            "go straight, stop at mean length": (GoStraightAgent(int(round(moves))), True),
            "random walk": (RandomWalkAgent(args.seed, 1.0 / moves), False),
            "directions program": (DirectionsProgramAgent(), False),
            "expert (privileged)": (ExpertAgent(), False),
        }
        results[n], values[n] = {}, {}
        for label, (agent, tf) in agents.items():
            results[n][label], values[n][label] = evaluate(agent, n, tf)
        results[n]["go straight, stop at mean length"]["moves"] = int(round(moves))
        timings[f"train_and_evaluate_{n}_s"] = time.perf_counter() - t
        con.print(f"{n}: trained and evaluated in {time.perf_counter() - t:.0f} s; "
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
        per_parts = {}
        for label, parts in PART_VARIANTS.items():
            cfg = replace(street_cfg, parts=parts)
            per_parts[label] = evaluate(DirectionsProgramAgent(), n, False, cfg)[1]["success"]
        base = per_parts["route only"]
        ablation["directions program"][n] = {
            label: {"parts": list(PART_VARIANTS[label]), "success": _summ({"success": v}, args.seed)["success"],
                    "success_minus_route_only": _diff(v, base, args.seed), "verdict": _verdict(_diff(v, base, args.seed))}
            for label, v in per_parts.items()
        }  # fmt: skip
    if not args.no_ablation:
        city = names[0]
        per_parts = {"all": values[city]["seq2seq"]}
        for label, parts in PART_VARIANTS.items():
            if label != "all":
                per_parts[label] = evaluate(train(city, parts, blind=False).policy(), city, True, replace(street_cfg, parts=parts))[1]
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

    # 5. Cross-city matrix (seq2seq).
    matrix: dict[str, dict[str, Any]] = {}
    if not args.no_cross_city:
        for src in names:
            matrix[src] = {}
            for dst in names:
                matrix[src][dst] = results[src]["seq2seq"] if src == dst else evaluate(models[src].policy(), dst, True)[0]
    timings["total_s"] = time.perf_counter() - t_start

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
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    for n in names:
        for who, style in (("seq2seq", "-"), ("seq2seq_blind", "--")):
            log = training_logs[n][who]
            ep = [r["epoch"] for r in log]
            axes[0].plot(ep, [r["loss"] for r in log], style, label=f"{n} {who}")
            axes[1].plot(ep, [r.get("dev_success", np.nan) * 100 for r in log], style, label=f"{n} {who}")
            axes[2].plot(ep, [r.get("dev_action_accuracy", np.nan) * 100 for r in log], style, label=f"{n} {who}")
    for ax, title in zip(axes, ("training loss", "dev success (%)", "dev teacher-forced accuracy (%)")):
        ax.set_title(title)
        ax.set_xlabel("epoch")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out_dir / "street_curves.png", dpi=100)
    plt.close(fig)

    result = {
        "benchmark": "street",
        "size": size,
        "command": "lingonav bench street " + " ".join(
            f"--{k.replace('_', '-')}" + ("" if isinstance(v, bool) else f" {v}")
            for k, v in opts.items() if v is not False and v is not None
        ),  # fmt: skip
        "options": opts,
        "defaults": DEFAULTS,
        "machine": {"python": platform.python_version(), "processor": platform.processor() or platform.machine()},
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
        "timings": timings,
    }
    (out_dir / "street.json").write_text(json.dumps(result, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    (out_dir / "street.md").write_text(_markdown(result, names), encoding="utf-8")
    con.print(f"wrote {out_dir / 'street.md'} and street.json in {timings['total_s']:.0f} s")
    return 0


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
           "the seq2seq ablation and the cross-city matrix) has not been run for these numbers; what holds below holds "
           "at this size only.", ""] if res["size"] != "default" else []),
        "Every agent runs through `lingonav.tasks.loop.run_episodes` on `StreetTaskBatch` and sees only its observations "
        "(instruction text, 8-view panorama features, compass, candidate headings/distances/view features); the expert is "
        "privileged (it reads the route) and marked so. Seq2seq: bi-LSTM 2x128 encoder over 128-d word embeddings, LSTM "
        "decoder with previous-action embedding and attention-pooled panorama, instruction attention, bilinear direction "
        f"scores; SGD lr {o['lr']}, momentum {o['momentum']}, batch {o['batch_size']}, {o['epochs']} epochs, the epoch chosen "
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
    lines += [f"| {k} | {v:.0f} |" for k, v in res["timings"].items()]
    lines.append("")
    return "\n".join(lines)
