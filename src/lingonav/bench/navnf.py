"""``lingonav bench navnf``: the NAV-NF benchmark.

Generates a NAV-NF dataset (procedural houses; feasible/infeasible pairs by the offline
rewriter and the verifier), audits 5% of the infeasible episodes, trains the supervised
one-stage agent and ROAM's room navigator by behaviour cloning (checkpoints picked on
val_seen), evaluates every agent on val_unseen and writes
``benchmarks/results/navnf.{md,json}`` and ``navnf.png``:

* the comparison table (Coverage, reach and explore lengths, Reach SR, Found SR, R&F SR,
  Reach SPL, R&F SPL; 95% intervals: Wilson for the rates Reach / Found / R&F SR, percentile
  bootstrap for the rest, see :func:`~lingonav.evaluation.navnf_metrics.summarize_navnf`);
* the ablation (one stage vs two stages, without vs with FREE);
* the same agents on the feasible episodes alone, scored as ObjectNav (SR, SPL).

``--full`` is the bigger configuration; ``--llm`` also runs the LLM-only agent on the
``llm`` backend (the server named by ``LINGONAV_LLM_BASE_URL`` / ``LINGONAV_LLM_MODEL``).
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

RESULTS = Path("benchmarks/results")

#: Rows of the comparison table: (agent key, label, stages).
AGENT_ROWS = (
    ("random", "Random", "1"),
    ("always_not_found", "Always NOT_FOUND", "1"),
    ("supervised", "Supervised graph agent (NOT_FOUND class)", "1"),
    ("llm_only", "LLM-only (offline rule planner)", "1"),
    ("roam_no_free", "ROAM without FREE", "2"),
    ("roam", "ROAM", "2"),
    ("expert", "Expert (reference paths)", "-"),
)
COLUMNS = (
    ("coverage", "Coverage"), ("reach_length", "Reach len (m)"), ("explore_length", "Explore len (m)"),
    ("reach_sr", "Reach SR"), ("found_sr", "Found SR"), ("reach_found_sr", "R&F SR"),
    ("reach_spl", "Reach SPL"), ("reach_found_spl", "R&F SPL"),
)  # fmt: skip


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--houses", type=int, default=None, help="houses (default 100; --full 200)")
    parser.add_argument("--pairs", type=int, default=None, help="feasible/infeasible pairs per house (default 8; --full 12)")
    parser.add_argument("--epochs", type=int, default=None, help="training epochs per model (default 12; --full 25)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--full", action="store_true", help="the bigger configuration")
    parser.add_argument("--llm", action="store_true", help="also run the LLM-only agent on the llm backend")
    parser.add_argument("--work", default="out/bench_navnf", help="where the dataset is written")
    parser.add_argument("--out", default=str(RESULTS), help="results directory")
    parser.add_argument("--boot", type=int, default=1000, help="bootstrap resamples")
    parser.set_defaults(func=run)


def _fmt(s: dict[str, float], digits: int = 2) -> str:
    if not np.isfinite(s["mean"]):
        return "-"
    return f"{s['mean']:.{digits}f} [{s['lo']:.{digits}f}, {s['hi']:.{digits}f}]"


def _feasible_objectnav(records: list[dict[str, Any]], episodes: dict[str, Any], n_boot: int, seed: int) -> dict[str, dict[str, float]]:
    """ObjectNav SR / SPL of the feasible episodes (STOP at a goal viewpoint; SPL against the reference path)."""
    from lingonav.evaluation.metrics import spl, summarize_many

    feas = [r for r in records if r["feasible"]]
    sr = np.array([float(r["answer"] == "stop" and r["terms"]["correct"]) for r in feas])
    length = np.array([r["metrics"]["path_length"] for r in feas])
    ref = np.array([episodes[r["episode_id"]].distance for r in feas])
    out = summarize_many({"sr": sr, "spl": np.asarray(spl(sr, ref, length), dtype=float)}, n_boot=n_boot, seed=seed,
                         method={"sr": "wilson", "spl": "bootstrap"})
    return {k: v.to_dict() | {"n": len(feas)} for k, v in out.items()}


def _plot(summaries: dict[str, dict[str, dict[str, float]]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = [lab for key, lab, _ in AGENT_ROWS if key in summaries]
    keys = [key for key, _, _ in AGENT_ROWS if key in summaries]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, metric, title in ((axes[0], "reach_found_sr", "Reach&Found SR"), (axes[1], "coverage", "Coverage (infeasible)")):
        m = np.array([summaries[k][metric]["mean"] for k in keys])
        lo = np.array([summaries[k][metric]["lo"] for k in keys])
        hi = np.array([summaries[k][metric]["hi"] for k in keys])
        ax.barh(range(len(keys)), m, xerr=[m - lo, hi - m], color="#1f77b4", capsize=3)
        ax.set_yticks(range(len(keys)), labels, fontsize=8)
        ax.invert_yaxis()
        ax.set_xlim(0, 1)
        ax.set_title(f"{title}, val_unseen, 95% CI")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def run(args: argparse.Namespace) -> int:
    from lingonav.agents.navnf_agents import (
        AlwaysNotFoundAgent,
        LLMNavNFAgent,
        Perception,
        RandomNavNFAgent,
        ROAMAgent,
        SupervisedNavNFAgent,
    )
    from lingonav.agents.baselines import ExpertAgent
    from lingonav.evaluation.navnf_metrics import summarize_navnf
    from lingonav.language.verifier import audit
    from lingonav.tasks.navnf import NavNFDatasetSpec, generate_navnf, write_navnf_dataset
    from lingonav.training.navnf_trainer import (
        NavNFTrainConfig,
        collect_demonstrations,
        log_rows,
        rollout,
        rollout_metric,
        train_scorer,
    )
    from lingonav.ui import console

    con = console()
    houses = args.houses or (200 if args.full else 100)
    pairs = args.pairs or (12 if args.full else 8)
    epochs = args.epochs or (25 if args.full else 12)
    t_start = time.perf_counter()
    timings: dict[str, float] = {}

    t0 = time.perf_counter()
    spec = NavNFDatasetSpec(houses=houses, pairs_per_house=pairs, val_seen_pairs=max(1, pairs // 4), seed=args.seed)
    splits, scenes, stats = generate_navnf(spec)
    write_navnf_dataset(args.work, splits, scenes, {"spec": asdict(spec), "stats": asdict(stats)})
    for s in scenes.values():
        Perception.of(s)
    timings["dataset"] = time.perf_counter() - t0
    counts = {k: len(v) for k, v in splits.items()}
    con.print(f"[bold]NAV-NF dataset[/]: {houses} houses, {counts} episodes, {stats}  ({timings['dataset']:.1f} s)")

    t0 = time.perf_counter()
    rep = audit([e for v in splits.values() for e in v], scenes, fraction=0.05, seed=args.seed)
    timings["audit"] = time.perf_counter() - t0
    con.print(f"audit: {rep.sampled} of {rep.population} infeasible episodes, error rate {rep.error_rate:.3f} "
              f"(detector alone {rep.detector_only_error_rate:.3f})")  # fmt: skip

    train, val_seen, val_unseen = splits["train"], splits["val_seen"], splits["val_unseen"]
    t0 = time.perf_counter()
    cfg = NavNFTrainConfig(epochs=epochs, seed=args.seed)
    reach_demos = collect_demonstrations(train, scenes, stage="reach")
    full_demos = collect_demonstrations(train, scenes, stage="full")
    navigator, nav_log = train_scorer(
        reach_demos, NavNFTrainConfig(**{**asdict(cfg), "scorer": cfg.scorer, "select_metric": "reach_sr"}),
        rollout_metric(lambda m: ROAMAgent(m), val_seen, scenes, "reach_sr"),
    )  # fmt: skip
    timings["train_navigator"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    supervised, sup_log = train_scorer(
        full_demos, cfg, rollout_metric(lambda m: SupervisedNavNFAgent(m), val_seen, scenes, "reach_found_sr")
    )
    timings["train_supervised"] = time.perf_counter() - t0
    con.print(f"trained: navigator on {len(reach_demos)} reach steps (best val_seen Reach SR "
              f"{max(r.val_metric for r in nav_log):.3f}), supervised on {len(full_demos)} steps (best val_seen R&F SR "
              f"{max(r.val_metric for r in sup_log):.3f})")  # fmt: skip

    agents: dict[str, Any] = {
        "random": RandomNavNFAgent(seed=args.seed),
        "always_not_found": AlwaysNotFoundAgent(seed=args.seed),
        "supervised": SupervisedNavNFAgent(supervised, seed=args.seed),
        "llm_only": LLMNavNFAgent(seed=args.seed),
        "roam_no_free": ROAMAgent(navigator, seed=args.seed, use_free=False),
        "roam": ROAMAgent(navigator, seed=args.seed, use_free=True),
        "expert": ExpertAgent(),
    }
    if args.llm:
        agents["llm_only_server"] = LLMNavNFAgent(seed=args.seed, planner="llm")
    by_id = {e.episode_id: e for e in val_unseen}
    summaries: dict[str, dict[str, dict[str, float]]] = {}
    feasible_tables: dict[str, dict[str, dict[str, float]]] = {}
    per_episode: dict[str, list[dict[str, Any]]] = {}
    for key, agent in agents.items():
        t0 = time.perf_counter()
        recs = rollout(agent, val_unseen, scenes)
        timings[f"eval_{key}"] = time.perf_counter() - t0
        summaries[key] = {k: v.to_dict() for k, v in summarize_navnf([r["terms"] for r in recs], n_boot=args.boot, seed=args.seed).items()}
        feasible_tables[key] = _feasible_objectnav(recs, by_id, args.boot, args.seed)
        per_episode[key] = [{"episode_id": r["episode_id"], "answer": r["answer"], **r["terms"]} for r in recs]
        if hasattr(agent, "chat") and agent.chat is not None:
            summaries[key]["llm_counters"] = agent.chat.counters.to_dict()  # type: ignore[assignment]
    timings["total"] = time.perf_counter() - t_start

    # --- the targets, checked on the numbers just measured --------------------------------------
    single = [k for k, _, st in AGENT_ROWS if st == "1" and k in summaries]
    roam = summaries["roam"]["reach_found_sr"]
    best_single = max(single, key=lambda k: summaries[k]["reach_found_sr"]["mean"])
    targets = {
        "roam_above_every_single_stage_rf_sr_non_overlapping": all(roam["lo"] > summaries[k]["reach_found_sr"]["hi"] for k in single),
        "best_single_stage": best_single,
        "free_effect_on_coverage": summaries["roam"]["coverage"]["mean"] - summaries["roam_no_free"]["coverage"]["mean"],
        "free_effect_on_explore_length": summaries["roam"]["explore_length"]["mean"] - summaries["roam_no_free"]["explore_length"]["mean"],
        "always_not_found_rf_spl": summaries["always_not_found"]["reach_found_spl"]["mean"],
        "wall_seconds": timings["total"],
    }
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    payload = {
        "benchmark": "navnf",
        "command": "lingonav bench navnf" + (" --full" if args.full else "") + (f" --houses {args.houses}" if args.houses else "")
        + (f" --pairs {args.pairs}" if args.pairs else "") + (f" --epochs {args.epochs}" if args.epochs else ""),
        "machine": {"platform": platform.platform(), "python": platform.python_version()},
        "config": {"houses": houses, "pairs_per_house": pairs, "epochs": epochs, "seed": args.seed, "bootstrap": args.boot},
        "dataset": {"counts": counts, "build_stats": asdict(stats)},
        "audit": rep.to_dict(),
        "training": {"navigator": log_rows(nav_log), "supervised": log_rows(sup_log),
                     "reach_steps": len(reach_demos), "full_steps": len(full_demos)},  # fmt: skip
        "val_unseen": summaries,
        "feasible_objectnav": feasible_tables,
        "targets": targets,
        "timings_s": timings,
        "episodes": per_episode,
    }
    (out / "navnf.json").write_text(json.dumps(payload, indent=1) + "\n")
    _plot(summaries, out / "navnf.png")
    (out / "navnf.md").write_text(_markdown(payload) + "\n")
    from rich.table import Table

    table = Table(title="NAV-NF, val_unseen (mean [95% interval: Wilson for SR, bootstrap otherwise])")
    table.add_column("agent")
    for _, lab in COLUMNS:
        table.add_column(lab, justify="right")
    for key, lab, _ in AGENT_ROWS:
        if key in summaries:
            table.add_row(lab, *[_fmt(summaries[key][c], 1 if "length" in c else 2) for c, _ in COLUMNS])
    con.print(table)
    con.print(f"targets: {targets}")
    con.print(f"wrote {out / 'navnf.md'}, {out / 'navnf.json'}, {out / 'navnf.png'} in {timings['total']:.0f} s")
    return 0


def _markdown(p: dict[str, Any]) -> str:
    s = p["val_unseen"]
    n_unseen = p["dataset"]["counts"]["val_unseen"]
    lines = [
        "# NAV-NF benchmark",
        "",
        f"`{p['command']}` -- {p['config']['houses']} procedural houses, {p['config']['pairs_per_house']} "
        f"feasible/infeasible pairs per house, {p['config']['epochs']} epochs; episodes per split {p['dataset']['counts']}. "
        f"Wall time {p['timings_s']['total']:.0f} s on a shared 2-core CPU machine ({p['machine']['platform']}).",
        "",
        f"All numbers are on **val_unseen** ({n_unseen} episodes, half infeasible, in houses never trained on), "
        "mean [95% interval: Wilson score interval for the rates Reach SR, Found SR, R&F SR and ObjectNav SR; percentile "
        "bootstrap for the other metrics, episodes resampled within feasible / infeasible]. "
        "Definitions: `lingonav.evaluation.navnf_metrics` (Coverage, explore length and R&F SPL are over the infeasible "
        "episodes; R&F SR over all, a correct answer being NOT_FOUND on infeasible and STOP at the object on feasible ones).",
        "",
        "Every agent observes the same things (`lingonav.agents.navnf_agents`): the room type of its viewpoint and of each "
        "candidate's, FREE toward each candidate, and the object detector's names (confidence >= 0.7) with their depths "
        "at its viewpoint and at each candidate's -- the learned agents as features, the LLM-only agent as text. "
        "ROAM's stage 2 explores the room it reached, remembering where the instruction's object (and landmark) was "
        "detected and how near, then walks to the best such viewpoint and STOPs, or answers NOT_FOUND when the room "
        "is covered without a sighting.",
        "",
        "## Comparison",
        "",
        "| agent | stages | " + " | ".join(lab for _, lab in COLUMNS) + " | F1 found |",
        "|---|---|" + "---|" * (len(COLUMNS) + 1),
    ]
    for key, lab, st in AGENT_ROWS:
        if key in s:
            cells = [_fmt(s[key][c], 1 if "length" in c else 2) for c, _ in COLUMNS]
            lines.append(f"| {lab} | {st} | " + " | ".join(cells) + f" | {s[key]['found_f1']['mean']:.2f} |")
    lines += [
        "",
        "## Ablation",
        "",
        "| variant | Coverage | Explore len (m) | R&F SR | R&F SPL |",
        "|---|---|---|---|---|",
    ]
    for key, lab in (("supervised", "one stage (the scorer decides moves, STOP and NOT_FOUND)"),
                     ("roam_no_free", "two stages, without FREE"), ("roam", "two stages, with FREE (ROAM)")):  # fmt: skip
        lines.append(f"| {lab} | {_fmt(s[key]['coverage'])} | {_fmt(s[key]['explore_length'], 1)} | "
                     f"{_fmt(s[key]['reach_found_sr'])} | {_fmt(s[key]['reach_found_spl'])} |")  # fmt: skip
    f = p["feasible_objectnav"]
    lines += [
        "",
        "## The same agents on the feasible episodes only (ObjectNav)",
        "",
        "| agent | SR | SPL |",
        "|---|---|---|",
    ]
    for key, lab, _ in AGENT_ROWS:
        if key in f:
            lines.append(f"| {lab} | {_fmt(f[key]['sr'])} | {_fmt(f[key]['spl'])} |")
    t = p["targets"]
    a = p["audit"]
    b = p["dataset"]["build_stats"]
    lines += [
        "",
        "## Dataset, audit, targets",
        "",
        f"- Pipeline counts: {b['sampled']} ObjectNav episodes drawn, {b['pairs']} pairs kept; dropped: "
        f"{b['goal_outside_room']} whose reference path ends outside the target room, {b['low_coverage']} with explore coverage < 85%, "
        f"{b['trivial_explore']} with a zero-length explore path, {b['rewrite_failed']} without a verified rewrite. "
        f"{b['landmark_pairs']} pairs have a landmark ({b['tsp_tours']} exact tours, {b['greedy_paths']} greedy paths); "
        f"{b['verifier_rejections']} rewrites were rejected by the verifier and retried.",
        f"- Audit (5% of the infeasible episodes, {a['sampled']} of {a['population']}): error rate {a['error_rate']:.3f} "
        f"against the ground truth (same name or category in, or visible from, the room); a detector-only verifier "
        f"would have {a['detector_only_error_rate']:.3f}.",
        f"- ROAM above every single-stage baseline in R&F SR with non-overlapping intervals: "
        f"**{t['roam_above_every_single_stage_rf_sr_non_overlapping']}** (best single-stage: {t['best_single_stage']}; "
        f"ROAM {_fmt(s['roam']['reach_found_sr'])} vs "
        + ", ".join(f"{k} {_fmt(s[k]['reach_found_sr'])}" for k, _, st in AGENT_ROWS if st == "1" and k in s) + ").",
        f"- FREE's effect (ROAM minus ROAM without FREE): coverage {t['free_effect_on_coverage']:+.3f}, "
        f"explore length {t['free_effect_on_explore_length']:+.2f} m.",
        f"- Always-NOT_FOUND R&F SPL: {t['always_not_found_rf_spl']:.3f}.",
        "",
        "Timings (s): " + ", ".join(f"{k} {v:.1f}" for k, v in p["timings_s"].items()) + ".",
        "",
        "![R&F SR and coverage](navnf.png)",
    ]
    return "\n".join(lines)
