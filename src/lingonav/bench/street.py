"""``lingonav bench street``: procedural cities, the seq2seq agent, the cross-city matrix and
the instruction-part ablation.

What the default run does (every number in the outputs comes from it):

1. builds ``--cities`` cities (the :data:`~lingonav.world.city.CITY_STYLES`), 10 regions
   each (7 train, 1 dev, 2 test), renders and encodes every (node, view);
2. samples ``--train-routes`` routes per train region and ``--test-routes`` per test region,
   with instructions; writes per-city statistics (points, paths, vocabulary, instruction and
   path lengths) and their histograms;
3. trains one seq2seq agent per city on all three instruction parts (teacher forcing, SGD),
   and evaluates it on every city's test routes (student forcing): success (stop within
   40 m), oracle success, teacher-forced action accuracy, error distance, nDTW, TC, SPD, SED;
   the random walk is evaluated on every city as the floor;
4. on the first city, trains three more agents reading only the route description, route +
   orientation, and route + goal description, and reports paired-bootstrap differences of
   success against route-only (does orientation / the goal description raise success?).

Outputs in ``--out`` (default ``benchmarks/results``): ``street.md``, ``street.json`` and
``street_heatmap_{success,oracle_success,action_accuracy,error_distance}.png``,
``street_stats.png``. Intervals are 95%: Wilson score intervals for the binary rates (success,
oracle success, TC; :data:`RATE_METRICS`), percentile bootstrap over test episodes for the
other metrics and for the paired differences (:func:`lingonav.evaluation.metrics.summarize`,
:func:`~lingonav.evaluation.metrics.paired_difference`).
"""

from __future__ import annotations

import argparse
import json
import platform
import time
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
HEATMAP_METRICS = ("success", "oracle_success", "action_accuracy", "error_distance")


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--cities", type=int, default=4, help="number of cities (styles), 1-4 (default 4)")
    parser.add_argument("--regions", type=int, default=10, help="regions per city (default 10: 7 train, 1 dev, 2 test)")
    parser.add_argument("--train-routes", type=int, default=100, help="routes per train region (default 100)")
    parser.add_argument("--test-routes", type=int, default=400, help="routes per test region (default 400: at ~1%% success, 100 leave every interval touching 0)")
    parser.add_argument("--epochs", type=int, default=5, help="training epochs per agent (default 5)")
    parser.add_argument("--batch-size", type=int, default=32)
    parser.add_argument("--lr", type=float, default=0.001, help="SGD learning rate (default 0.001)")
    parser.add_argument("--momentum", type=float, default=0.9, help="SGD momentum (default 0.9)")
    parser.add_argument("--threads", type=int, default=1, help="torch.set_num_threads (default 1)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-ablation", action="store_true", help="skip the instruction-part ablation")
    parser.add_argument("--out", default="benchmarks/results", help="output folder (default benchmarks/results)")
    parser.set_defaults(func=run)


#: Per-episode 0/1 outcomes, summarized with Wilson intervals; every other metric is bootstrapped.
RATE_METRICS = frozenset({"success", "oracle_success", "tc"})
INTERVALS = ("95%: Wilson score intervals for success, oracle success and TC; percentile bootstrap over test "
             "episodes (1000 resamples) for the other metrics and the paired differences "
             "(lingonav.evaluation.metrics.summarize / paired_difference)")  # fmt: skip


def _summ(values: Any, seed: int, metric: str) -> dict[str, float]:
    from lingonav.evaluation.metrics import summarize

    method = "wilson" if metric in RATE_METRICS else "bootstrap"
    return summarize(np.asarray(values, dtype=float), seed=seed, method=method).to_dict()


def _diff(a: Any, b: Any, seed: int) -> dict[str, float]:
    from lingonav.evaluation.metrics import paired_difference

    return paired_difference(np.asarray(a, dtype=float), np.asarray(b, dtype=float), seed=seed).to_dict()


def _fmt(s: dict[str, float], pct: bool = True, digits: int = 1) -> str:
    k = 100.0 if pct else 1.0
    return f"{s['mean'] * k:.{digits}f} [{s['lo'] * k:.{digits}f}, {s['hi'] * k:.{digits}f}]"


def run(args: argparse.Namespace) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from lingonav.language.speaker import instruction_stats, tokenize
    from lingonav.tasks.street import (
        FeatureTable,
        random_walk_policy,
        run_policy,
        sample_routes,
        score_trajectories,
        view_features,
    )
    from lingonav.training.street_trainer import (
        StreetTrainConfig,
        evaluate_student_forcing,
        mean_route_steps,
        teacher_forced_accuracy,
        train_street_agent,
    )
    from lingonav.ui import console
    from lingonav.world.city import CITY_STYLES, generate_city

    con = console()
    if not 1 <= args.cities <= len(CITY_STYLES):
        raise OptionError("--cities", f"must be in 1..{len(CITY_STYLES)}, got {args.cities}")
    if args.regions < 10:
        raise OptionError("--regions", "needs at least 10 regions (7 train, 1 dev, 2 test)")
    t_start = time.perf_counter()
    timings: dict[str, float] = {}
    out_dir = Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)

    # 1-2. Cities, features, routes.
    t0 = time.perf_counter()
    names = list(CITY_STYLES)[: args.cities]
    cities = {n: generate_city(args.seed + k, n, args.regions) for k, n in enumerate(names)}
    timings["generate_cities_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    tables = {n: FeatureTable(c.regions) for n, c in cities.items()}
    timings["render_features_s"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    train_eps, test_eps = {}, {}
    for n, c in cities.items():
        train_eps[n] = [e for r in c.split("train") for e in sample_routes(r, args.train_routes, args.seed)]
        test_eps[n] = [e for r in c.split("test") for e in sample_routes(r, args.test_routes, args.seed + 1)]
    timings["sample_routes_s"] = time.perf_counter() - t0
    con.print(f"cities built in {time.perf_counter() - t_start:.0f} s")

    stats: dict[str, Any] = {}
    for n, c in cities.items():
        eps = train_eps[n] + test_eps[n]
        texts = [e.instruction for e in eps]
        ist = instruction_stats(texts)
        steps = np.array([len(e.path) - 1 for e in eps])
        metres = np.array([e.distance for e in eps])
        stats[n] = {
            "regions": len(c.regions),
            "points": int(sum(len(r.graph) for r in c.regions)),
            "intersections": int(sum(len(r.intersections) for r in c.regions)),
            "buildings": int(sum(len(r.buildings) for r in c.regions)),
            "shops": int(sum(sum(b.kind == "shop" for b in r.buildings) for r in c.regions)),
            "paths": len(eps),
            "vocabulary": ist["vocabulary"],
            "instruction_tokens_mean": ist["mean_length"],
            "instruction_tokens_min": ist["min_length"],
            "instruction_tokens_max": ist["max_length"],
            "path_steps_mean": float(steps.mean()),
            "path_steps_std": float(steps.std()),
            "path_metres_mean": float(metres.mean()),
            "path_metres_std": float(metres.std()),
            "signs_per_view": float(np.mean([[len(v) for v in node] for r in c.regions for node in view_features(r).signs])),
        }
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

    # Random walk on every city (floor).
    random_rows: dict[str, Any] = {}
    for n, c in cities.items():
        start, step = random_walk_policy(args.seed, 1.0 / mean_route_steps(train_eps[n]))
        per = []
        for r in c.split("test"):
            eps = [e for e in test_eps[n] if e.scene_id == r.id]
            per += score_trajectories(r, eps, run_policy(r, eps, start, step, max_steps=80))
        random_rows[n] = {k: _summ([m[k] for m in per], args.seed, k) for k in per[0]}

    # 3. Cross-city matrix.
    def train(city: str, parts: tuple[str, ...]) -> Any:
        cfg = StreetTrainConfig(
            epochs=args.epochs, batch_size=args.batch_size, learning_rate=args.lr, momentum=args.momentum,
            seed=args.seed, threads=args.threads, parts=parts,
        )  # fmt: skip
        t = time.perf_counter()
        agent = train_street_agent(cities[city].regions, train_eps[city], tables[city], cfg,
                                   log_fn=lambda row: con.print(f"  [{city} {'+'.join(parts)}] " + ", ".join(f"{k} {v:.3f}" for k, v in row.items()), markup=False))  # fmt: skip
        timings[f"train_{city}_{'+'.join(parts)}_s"] = time.perf_counter() - t
        return agent

    def evaluate(agent: Any, city: str) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        regions = cities[city].regions
        acc = teacher_forced_accuracy(agent, regions, test_eps[city], tables[city])
        _, per = evaluate_student_forcing(agent, regions, test_eps[city], tables[city])
        values = {k: np.array([m[k] for m in per]) for k in per[0]}
        values["action_accuracy"] = acc
        return {k: _summ(v, args.seed, k) for k, v in values.items()}, values

    matrix: dict[str, dict[str, Any]] = {}
    diag_values: dict[str, dict[str, np.ndarray]] = {}
    training_logs: dict[str, Any] = {}
    for src in names:
        t = time.perf_counter()
        agent = train(src, PART_VARIANTS["all"])
        training_logs[src] = agent.log
        matrix[src] = {}
        for dst in names:
            summary, values = evaluate(agent, dst)
            matrix[src][dst] = summary
            if src == dst:
                diag_values[src] = values
        con.print(f"{src}: trained and evaluated in {time.perf_counter() - t:.0f} s")

    # 4. Ablation on the first city.
    ablation: dict[str, Any] = {}
    if not args.no_ablation:
        city = names[0]
        values_by = {"all": diag_values[city]}
        for label, parts in PART_VARIANTS.items():
            if label == "all":
                continue
            agent = train(city, parts)
            _, values_by[label] = evaluate(agent, city)
        base = values_by["route only"]
        for label in PART_VARIANTS:
            v = values_by[label]
            ablation[label] = {
                "parts": list(PART_VARIANTS[label]),
                **{k: _summ(v[k], args.seed, k) for k in ("success", "oracle_success", "action_accuracy", "error_distance", "ndtw")},
                "success_minus_route_only": _diff(v["success"], base["success"], args.seed),
                "oracle_success_minus_route_only": _diff(v["oracle_success"], base["oracle_success"], args.seed),
            }

    timings["total_s"] = time.perf_counter() - t_start

    # Heatmaps.
    for metric in HEATMAP_METRICS:
        grid = np.array([[matrix[s][d][metric]["mean"] for d in names] for s in names])
        fig, ax = plt.subplots(figsize=(1.6 * len(names) + 2, 1.4 * len(names) + 1.5))
        scale = 100.0 if metric != "error_distance" else 1.0
        im = ax.imshow(grid * scale, cmap="viridis" if metric != "error_distance" else "viridis_r")
        for i in range(len(names)):
            for j in range(len(names)):
                ax.text(j, i, f"{grid[i, j] * scale:.1f}", ha="center", va="center", color="w")
        ax.set_xticks(range(len(names)), names)
        ax.set_yticks(range(len(names)), names)
        ax.set_xlabel("target city (test regions)")
        ax.set_ylabel("source city (trained on)")
        unit = "%" if metric != "error_distance" else "m"
        ax.set_title(f"{metric.replace('_', ' ')} ({unit})")
        fig.colorbar(im, ax=ax)
        fig.tight_layout()
        fig.savefig(out_dir / f"street_heatmap_{metric}.png", dpi=100)
        plt.close(fig)

    result = {
        "benchmark": "street",
        "command": "lingonav bench street " + " ".join(
            f"--{k.replace('_', '-')}" + ("" if isinstance(v, bool) else f" {v}")
            for k, v in vars(args).items()
            if k not in ("func", "entry", "command") and v is not False
        ),
        "options": {k: v for k, v in vars(args).items() if k not in ("func", "entry", "command")},
        "machine": {"python": platform.python_version(), "processor": platform.processor() or platform.machine()},
        "intervals": INTERVALS,
        "stats": stats,
        "random_walk": random_rows,
        "cross_city": matrix,
        "ablation": ablation,
        "training_logs": training_logs,
        "timings": timings,
    }
    (out_dir / "street.json").write_text(json.dumps(result, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    (out_dir / "street.md").write_text(_markdown(result, names), encoding="utf-8")
    con.print(f"wrote {out_dir / 'street.md'} and street.json in {timings['total_s']:.0f} s")
    return 0


def _markdown(res: dict[str, Any], names: list[str]) -> str:
    o = res["options"]
    st, rw, mx, ab = res["stats"], res["random_walk"], res["cross_city"], res["ablation"]
    lines = [
        "# Street route following (`lingonav bench street`)",
        "",
        f"Command: `{res['command']}`. Wall time {res['timings']['total_s'] / 60:.1f} min on this machine "
        f"(2 shared CPU cores; torch threads {o['threads']}). Intervals: {res['intervals']}.",
        "",
        "Seq2seq agent: bi-LSTM 2x128 instruction encoder, LSTM decoder with previous-action embedding and "
        "attention-pooled 8-view visual input, instruction attention, bilinear direction scores "
        f"(CNN stand-in + OCR + heading); SGD lr {o['lr']}, momentum {o['momentum']}, batch {o['batch_size']}, "
        f"{o['epochs']} epochs, teacher forcing for training, student forcing (greedy) for evaluation, at most 80 moves.",
        "",
        "## Cities and routes",
        "",
        "| city | regions | points | intersections | shops | paths | vocabulary | instruction tokens (mean, min-max) | path steps (mean ± sd) | path metres (mean ± sd) | signs per view |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for n in names:
        s = st[n]
        lines.append(
            f"| {n} | {s['regions']} | {s['points']} | {s['intersections']} | {s['shops']} | {s['paths']} | {s['vocabulary']} | "
            f"{s['instruction_tokens_mean']:.1f} ({s['instruction_tokens_min']}-{s['instruction_tokens_max']}) | "
            f"{s['path_steps_mean']:.1f} ± {s['path_steps_std']:.1f} | {s['path_metres_mean']:.0f} ± {s['path_metres_std']:.0f} | {s['signs_per_view']:.2f} |"
        )
    lines += ["", "Histograms: `street_stats.png`.", "", "## Seq2seq vs random walk (trained and tested on the same city)", "",
              "| city | agent | success % | oracle success % | action accuracy % | error distance m | nDTW % | TC % | SPD hops | SED % |",
              "|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    above = []
    for n in names:
        for label, row in (("seq2seq", mx[n][n]), ("random walk", rw[n])):
            acc = _fmt(row["action_accuracy"]) if "action_accuracy" in row else "-"
            lines.append(
                f"| {n} | {label} | {_fmt(row['success'])} | {_fmt(row['oracle_success'])} | {acc} | "
                f"{_fmt(row['error_distance'], False, 0)} | {_fmt(row['ndtw'])} | {_fmt(row['tc'])} | {_fmt(row['spd'], False, 1)} | {_fmt(row['sed'])} |"
            )
        above.append((n, mx[n][n]["success"]["lo"] > rw[n]["success"]["hi"], mx[n][n]["success"]["mean"] > rw[n]["success"]["mean"]))
    lines += ["", "## Cross-city matrix (rows: trained on; columns: tested on)", ""]
    for metric in HEATMAP_METRICS:
        pct = metric != "error_distance"
        lines += [f"**{metric.replace('_', ' ')}** ({'%' if pct else 'm'}), `street_heatmap_{metric}.png`", "",
                  "| source \\ target | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]  # fmt: skip
        for s in names:
            lines.append(f"| {s} | " + " | ".join(_fmt(mx[s][d][metric], pct, 1 if pct else 0) for d in names) + " |")
        lines.append("")
    if ab:
        lines += [f"## Instruction-part ablation ({names[0]})", "",
                  "| instruction | success % | oracle success % | action accuracy % | error distance m | success - route only (pp) |",
                  "|---|---|---|---|---|---|"]  # fmt: skip
        for label, row in ab.items():
            lines.append(
                f"| {label} | {_fmt(row['success'])} | {_fmt(row['oracle_success'])} | {_fmt(row['action_accuracy'])} | "
                f"{_fmt(row['error_distance'], False, 0)} | {_fmt(row['success_minus_route_only'])} |"
            )
        lines.append("")
    lines += ["## The seed's predictions, checked", ""]
    s0 = [st[n]["path_steps_mean"] for n in names]
    m0 = [st[n]["path_metres_mean"] for n in names]
    lines.append(
        f"- Route statistics of the same order as Touchdown's 38.6 steps / 770 m: mean {min(s0):.1f}-{max(s0):.1f} steps and "
        f"{min(m0):.0f}-{max(m0):.0f} m per city: **{'holds' if 25 <= np.mean(s0) <= 55 and 400 <= np.mean(m0) <= 1200 else 'does not hold'}**."
    )
    gaps = [mx[n][n]["oracle_success"]["mean"] - mx[n][n]["success"]["mean"] for n in names]
    lines.append(
        f"- A large gap between oracle success and success: oracle minus success {min(gaps) * 100:.1f}-{max(gaps) * 100:.1f} pp "
        f"across cities: **{'holds' if min(gaps) > 0.05 else 'does not hold'}**."
    )
    strict = [n for n, s, _ in above if s]
    means = [n for n, _, m in above if m]
    lines.append(
        f"- Seq2seq above the random walk on every city: mean success higher on {len(means)}/{len(names)} cities, with "
        f"non-overlapping 95% intervals on {len(strict)}/{len(names)} ({', '.join(strict) or 'none'}): "
        f"**{'holds' if len(strict) == len(names) else 'holds on means only' if len(means) == len(names) else 'does not hold'}**."
    )
    if ab:
        for label in ("+ orientation", "+ goal description", "all"):
            d = ab[label]["success_minus_route_only"]
            verdict = "raises success (interval above 0)" if d["lo"] > 0 else "lowers success (interval below 0)" if d["hi"] < 0 else "no significant change (interval contains 0)"
            lines.append(f"- {label} vs route only: {_fmt(d)} pp: **{verdict}**.")
    lines += ["", "## Timings", "", "| step | seconds |", "|---|---|"]
    lines += [f"| {k} | {v:.0f} |" for k, v in res["timings"].items()]
    lines += ["", "Dev regions are generated but not used (no model selection: every agent is the one after the last epoch).", ""]
    return "\n".join(lines)
