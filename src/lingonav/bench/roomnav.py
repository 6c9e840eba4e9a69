"""``lingonav bench roomnav``: the RoomNav ablation of common-sense and semantic modules.

Pipeline (one seed of everything per ``--seeds``):

1. procedural houses split by house: ``train`` (IL, PPO, encoder pre-training) and
   ``val_unseen`` (evaluation, and the label-free SIL rollouts); RoomNav episodes per house,
   difficulty terciles over the evaluation episodes;
2. the shared visual encoder pre-trained on views of the training houses, then frozen;
3. expert demonstrations (shortest-path follower with DART noise) on the training houses;
4. per module combination and seed: IL, DAgger rounds on the training houses (the expert
   labels the states the navigator visits), then PPO fine-tuning (CS/SU frozen), evaluated
   greedily on val_unseen after IL + DAgger and after PPO; SIL (on the val_unseen houses, from SU_RD's pseudo
   labels) for the SU_CR+SU_RD and SU_PN+SU_RD models;
5. random and forward-only agents on the same episodes;
6. the ablation table (95% intervals over episodes pooled across seeds: Wilson for the success
   rates, percentile bootstrap otherwise), the four
   findings of the source paper as paired differences with intervals, PPO curves and the
   room-embedding figure (before / after SIL, beside the house map).

Outputs: ``<out>/roomnav.md``, ``roomnav.json``, ``roomnav_ppo.png``, ``roomnav_embeddings.png``.
No hyperparameter is chosen on the evaluation episodes.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from lingonav.errors import OptionError

#: Module combinations of the ablation (the issue's list), then SIL on two of them.
COMBINATIONS: tuple[str, ...] = (
    "baseline", "CS_Nxt", "CS_RS", "CS_Nxt+CS_RS", "SU_CR", "SU_RD", "SU_PN", "SU_CR+SU_RD",
    "CS_Nxt+SU_PN", "CS_Nxt+SU_CR",
)  # fmt: skip
SIL_COMBINATIONS: tuple[str, ...] = ("SU_CR+SU_RD", "SU_PN+SU_RD")
CS_ONLY = ("CS_Nxt", "CS_RS", "CS_Nxt+CS_RS")
SU_ONLY = ("SU_CR", "SU_RD", "SU_PN", "SU_CR+SU_RD")
COMBINED = ("CS_Nxt+SU_PN", "CS_Nxt+SU_CR")
#: Suffix of the rows evaluated before PPO (imitation, then DAgger when the size has rounds).
IL_SUFFIX = " (IL)"


@dataclass
class BenchSize:
    """How big a run is."""

    train_houses: int
    unseen_houses: int
    train_episodes_per_house: int
    eval_episodes_per_house: int
    rooms: tuple[int, int]
    max_steps: int
    pretrain_views: int
    pretrain_epochs: int
    il_epochs: int
    ppo_updates: int
    ppo_envs: int
    ppo_steps: int
    sil_steps: int
    seeds: int
    hidden: int = 64
    il_batch: int = 8  # episodes per IL batch (small: more gradient steps per epoch)
    dagger_iterations: int = 2  # DAgger rounds after IL (0: IL only)
    dagger_episodes: int = 80  # training episodes rolled out per DAgger round
    dagger_epochs: int = 2  # epochs on the aggregate per DAgger round
    depth_bins: int = 8  # free-space profile of each view appended to its RGB features (0: RGB only)
    # 30-degree turns (Habitat's): with 10 the expert re-aims every few steps, which three
    # 90-degree views cannot tell apart, and the clone turns in place.
    turn_angle_deg: float = 30.0
    demo_noise: float = 0.1  # DART noise of the expert demonstrations


SIZES: dict[str, BenchSize] = {
    "tiny": BenchSize(3, 1, 4, 4, (5, 6), 40, 40, 1, 1, 1, 4, 8, 1, 1, hidden=16, dagger_iterations=1, dagger_episodes=4, dagger_epochs=1),
    # 30 training houses and 25 IL epochs: chosen on the houses of --seed 1 (baseline only, one
    # seed): 10 houses / 8 epochs gave SR 0.07 after PPO (0.16 after IL), 30 / 25 gave 0.26 (0.28).
    "default": BenchSize(30, 3, 30, 20, (6, 10), 150, 250, 6, 25, 4, 16, 48, 3, 3, dagger_episodes=60),
    "large": BenchSize(40, 8, 50, 40, (6, 12), 300, 400, 10, 20, 30, 32, 64, 10, 5, hidden=128),
}


def configure(parser: argparse.ArgumentParser) -> None:
    """Options of ``lingonav bench roomnav``."""
    parser.add_argument("--size", choices=sorted(SIZES), default="default", help="run size (default: %(default)s)")
    parser.add_argument("--seeds", type=int, default=None, help="seeds per model (default: the size's)")
    parser.add_argument("--seed", type=int, default=0, help="base seed of houses, episodes and training")
    parser.add_argument("--out", default="benchmarks/results", help="output directory (default: %(default)s)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default: %(default)s)")
    parser.add_argument("--only", default=None, help="comma-separated module combinations to run (default: all)")
    parser.set_defaults(func=_main)


def _main(args: argparse.Namespace) -> int:
    from lingonav.ui import console

    con = console()
    size = SIZES[args.size]
    if args.seeds is not None:
        if args.seeds < 1:
            raise OptionError("--seeds", f"must be at least 1, got {args.seeds}")
        size = replace(size, seeds=args.seeds)
    only = None if args.only is None else tuple(s.strip() for s in args.only.split(",") if s.strip())
    report = run_bench(size, Path(args.out), seed=args.seed, threads=args.threads, only=only, log=con.print, size_name=args.size)
    con.print(f"wrote {report['outputs']} in {report['wall_seconds']:.0f} s")
    return 0


def _per_episode(results: Sequence[dict[str, Any]], metric: str) -> np.ndarray:
    return np.array([float(r["metrics"][metric]) for r in results])


def run_bench(
    size: BenchSize,
    out: Path,
    *,
    seed: int = 0,
    threads: int = 1,
    only: Sequence[str] | None = None,
    log: Callable[[str], None] = print,
    size_name: str = "custom",
) -> dict[str, Any]:
    """Run the ablation and write the table, JSON and figures under ``out``; returns the JSON report."""
    import torch

    from lingonav.agents.baselines import ForwardOnlyAgent, RandomAgent
    from lingonav.agents.roomnav_models import RoomNavModelConfig, modules_label, parse_modules
    from lingonav.agents.visual_encoder import PanoramaFeaturizer, PretrainConfig, VisualEncoderConfig, pretrain_visual_encoder
    from lingonav.datasets.generate import derived_seed
    from lingonav.evaluation.embeddings import embedding_report, plot_embeddings
    from lingonav.tasks.roomnav import RoomNavConfig, assign_difficulty, sample_roomnav_episodes
    from lingonav.training import roomnav_trainer as RT
    from lingonav.world.house import generate_house

    t_start = time.perf_counter()
    torch.set_num_threads(threads)
    combos = list(COMBINATIONS) if only is None else [c for c in COMBINATIONS if c in only or modules_label(parse_modules(c)) in only]
    sil_combos = list(SIL_COMBINATIONS) if only is None else [c for c in SIL_COMBINATIONS if c in only]
    for c in sil_combos:
        if c not in combos:
            combos.append(c)
    out.mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {}

    # 1. houses and episodes
    t0 = time.perf_counter()
    task = RoomNavConfig(max_steps=size.max_steps, turn_angle_deg=size.turn_angle_deg)
    train_houses = [generate_house(seed * 1_000_003 + k, rooms=size.rooms) for k in range(size.train_houses)]
    unseen_houses = [generate_house(seed * 1_000_003 + 10_000 + k, rooms=size.rooms) for k in range(size.unseen_houses)]
    scenes = {s.id: s for s in train_houses + unseen_houses}
    train_eps = [e for s in train_houses for e in sample_roomnav_episodes(s, size.train_episodes_per_house, seed=derived_seed(seed, "train", s.id), config=task)]
    eval_eps = [e for s in unseen_houses for e in sample_roomnav_episodes(s, size.eval_episodes_per_house, seed=derived_seed(seed, "val_unseen", s.id), config=task, split="val_unseen")]
    sil_eps = [e for s in unseen_houses for e in sample_roomnav_episodes(s, size.eval_episodes_per_house, seed=derived_seed(seed, "sil", s.id), config=task, split="val_unseen")]
    bounds = assign_difficulty(eval_eps)
    timings["data"] = time.perf_counter() - t0
    log(f"houses: {len(train_houses)} train, {len(unseen_houses)} val_unseen; episodes: {len(train_eps)} train, {len(eval_eps)} eval")

    # 2. visual encoder
    t0 = time.perf_counter()
    enc_cfg = VisualEncoderConfig()
    pre = pretrain_visual_encoder(train_houses, PretrainConfig(encoder=enc_cfg, views_per_scene=size.pretrain_views, epochs=size.pretrain_epochs, seed=seed, threads=threads))
    featurizer = PanoramaFeaturizer(pre.encoder, enc_cfg, depth_bins=size.depth_bins)
    timings["encoder"] = time.perf_counter() - t0
    log(f"encoder: {pre.views} views, val room accuracy {pre.log[-1].val_room_accuracy:.3f} ({timings['encoder']:.0f} s)")

    # 3. demonstrations
    t0 = time.perf_counter()
    demo_records = RT.rollout(train_eps, scenes, featurizer, RT.ExpertController(noise=size.demo_noise, seed=seed), task_config=task, num_slots=40)
    samples = RT.make_samples(demo_records, scenes, seed=seed)
    timings["demos"] = time.perf_counter() - t0
    log(f"demos: {len(samples)} of {len(demo_records)} expert episodes, {sum(len(s.labels.actions) for s in samples)} steps ({timings['demos']:.0f} s)")

    # 4. baselines
    results: dict[str, list[list[dict[str, Any]]]] = {}
    for name, agent_cls in (("random", RandomAgent), ("forward-only", ForwardOnlyAgent)):
        runs = []
        for k in range(size.seeds):
            ctrl = RT.AgentController(agent_cls(seed=seed + k))
            runs.append([r.result for r in RT.rollout(eval_eps, scenes, featurizer, ctrl, task_config=task, num_slots=50, record=False)])
        results[name] = runs

    # 5. models
    ppo_curves: dict[str, list[list[dict[str, float]]]] = {}
    il_logs: dict[str, list[list[dict[str, float]]]] = {}
    sil_logs: dict[str, list[list[dict[str, float]]]] = {}
    dagger_logs: dict[str, list[list[dict[str, float]]]] = {}
    embeddings: dict[str, dict[str, np.ndarray]] = {}
    model_seconds: dict[str, float] = {}
    for combo in combos:
        mods = parse_modules(combo)
        for k in range(size.seeds):
            t0 = time.perf_counter()
            s = seed * 100 + k
            mcfg = RoomNavModelConfig(modules=mods, feature_dim=featurizer.dim, hidden=size.hidden, visual_dim=size.hidden)
            il_cfg = RT.ILConfig(model=mcfg, epochs=size.il_epochs, batch_size=size.il_batch, seed=s, threads=threads)
            model, ilog = RT.train_il(samples, il_cfg)
            il_logs.setdefault(combo, []).append([asdict(x) for x in ilog])
            if size.dagger_iterations > 0:
                dcfg = RT.DAggerConfig(iterations=size.dagger_iterations, episodes_per_iteration=size.dagger_episodes, epochs_per_iteration=size.dagger_epochs, seed=s)
                model, dlog = RT.train_dagger(model, featurizer, samples, train_eps, scenes, dcfg, il=il_cfg, task_config=task)
                dagger_logs.setdefault(combo, []).append([asdict(x) for x in dlog])
            results.setdefault(f"{combo}{IL_SUFFIX}", []).append(RT.evaluate_navigator(model, featurizer, eval_eps, scenes, task_config=task))
            plog = RT.train_ppo(model, featurizer, train_eps, scenes, RT.PPOConfig(updates=size.ppo_updates, num_envs=size.ppo_envs, rollout_steps=size.ppo_steps, seed=s, threads=threads), task_config=task)
            ppo_curves.setdefault(combo, []).append([asdict(x) for x in plog])
            results.setdefault(combo, []).append(RT.evaluate_navigator(model, featurizer, eval_eps, scenes, task_config=task))
            if combo in sil_combos:
                before = model.room_embedding.weight.detach().numpy().copy()
                slog = RT.train_sil(model, featurizer, sil_eps, scenes, RT.SILConfig(steps=size.sil_steps, seed=s, threads=threads), anchor_samples=samples, task_config=task)
                sil_logs.setdefault(combo, []).append([asdict(x) for x in slog])
                results.setdefault(f"{combo} + SIL", []).append(RT.evaluate_navigator(model, featurizer, eval_eps, scenes, task_config=task))
                if k == 0:
                    embeddings[combo] = {"before SIL": before, "after SIL": model.room_embedding.weight.detach().numpy().copy()}
            model_seconds[f"{combo}/seed{k}"] = time.perf_counter() - t0
            r = results[combo][-1]
            log(f"{combo:>14} seed {k}: SR {np.mean(_per_episode(r, 'success')):.3f}  non-stop SR {np.mean(_per_episode(r, 'non_stop_success')):.3f}  ({model_seconds[f'{combo}/seed{k}']:.0f} s)")
    timings["models"] = float(sum(model_seconds.values()))

    # 6. summaries, findings, figures
    summaries = {name: _summarize_runs(runs, seed) for name, runs in results.items()}
    findings = _findings(results, seed)
    emb_house = unseen_houses[0]
    emb_report = {c: embedding_report(emb_house, e) for c, e in embeddings.items()}
    outputs = {"markdown": str(out / "roomnav.md"), "json": str(out / "roomnav.json")}
    if ppo_curves:
        outputs["ppo_figure"] = str(_plot_ppo(ppo_curves, out / "roomnav_ppo.png"))
    if embeddings:
        combo = "SU_PN+SU_RD" if "SU_PN+SU_RD" in embeddings else next(iter(embeddings))
        outputs["embedding_figure"] = str(plot_embeddings(
            emb_house, embeddings[combo], out / "roomnav_embeddings.png",
            title=f"{combo} (seed 0): room-type embeddings on unseen house {emb_house.id}",
        ))  # fmt: skip
    wall = time.perf_counter() - t_start
    report = {
        "bench": "roomnav",
        "size": size_name,
        "config": asdict(size) | {"seed": seed, "threads": threads, "difficulty_bounds_m": list(bounds)},
        "episodes": {"train": len(train_eps), "eval_val_unseen": len(eval_eps), "sil_val_unseen": len(sil_eps), "demos_kept": len(samples)},
        "encoder": {"views": pre.views, "log": [asdict(x) for x in pre.log]},
        "summaries": summaries,
        "findings": findings,
        "embeddings": {"house": emb_house.id, "report": emb_report},
        "ppo_curves": ppo_curves,
        "il_logs": il_logs,
        "dagger_logs": dagger_logs,
        "sil_logs": sil_logs,
        "timings_seconds": timings | {"wall": wall},
        "model_seconds": model_seconds,
        "outputs": outputs,
        "wall_seconds": wall,
    }
    Path(outputs["json"]).write_text(json.dumps(report, indent=1, default=float) + "\n")
    Path(outputs["markdown"]).write_text(_markdown(report))
    return report


def _summarize_runs(runs: Sequence[Sequence[dict[str, Any]]], seed: int) -> dict[str, Any]:
    """Metrics of episodes pooled over seeds (mean, 95% interval: Wilson for 0/1 rates, bootstrap otherwise), overall and per difficulty."""
    from lingonav.training.roomnav_trainer import summarize_roomnav

    pooled = [r for run in runs for r in run]
    return summarize_roomnav(pooled, seed=seed) | {"seeds": len(runs)}


def _episode_means(runs: Sequence[Sequence[dict[str, Any]]], metric: str, difficulty: str | None = None) -> np.ndarray:
    """Per evaluation episode, the metric averaged over seeds (runs share the episode order)."""
    keep = [i for i, r in enumerate(runs[0]) if difficulty is None or r.get("difficulty") == difficulty]
    return np.mean([[float(run[i]["metrics"][metric]) for i in keep] for run in runs], axis=0)


def _group(results: dict[str, list[list[dict[str, Any]]]], names: Sequence[str], metric: str, difficulty: str | None = None) -> np.ndarray | None:
    present = [n for n in names if n in results]
    if not present:
        return None
    return np.mean([_episode_means(results[n], metric, difficulty) for n in present], axis=0)


def _diff(a: np.ndarray | None, b: np.ndarray | None, seed: int) -> dict[str, Any] | None:
    from lingonav.evaluation.metrics import paired_difference

    if a is None or b is None:
        return None
    s = paired_difference(a, b, seed=seed)  # percentile bootstrap over episodes, never Wilson
    return {"mean": s.mean, "lo": s.lo, "hi": s.hi, "n": len(a), "holds": bool(s.lo > 0)}


def _findings(results: dict[str, list[list[dict[str, Any]]]], seed: int) -> dict[str, Any]:
    """The source paper's four findings as paired differences (per episode, seed-averaged) with 95% intervals."""
    base = ("baseline",)
    gap = {  # entered the target room but did not stop in it: non-stop success - success
        n: [[dict(r, metrics={"gap": r["metrics"]["non_stop_success"] - r["metrics"]["success"]}) for r in run] for run in runs]
        for n, runs in results.items()
    }
    f: dict[str, Any] = {
        "cs_helps_long_routes": {
            "claim": "CS modules raise success on hard (long) episodes over the baseline",
            "measure": "success on hard episodes: mean of CS_Nxt, CS_RS, CS_Nxt+CS_RS minus baseline",
            "difference": _diff(_group(results, CS_ONLY, "success", "hard"), _group(results, base, "success", "hard"), seed),
        },
        "su_helps_stopping": {
            "claim": "SU modules make the agent stop once it is in the target room",
            "measure": "baseline minus SU models (SU_CR, SU_RD, SU_PN, SU_CR+SU_RD) in 'entered but did not stop there' (non-stop success - success)",
            "difference": _diff(_group(gap, base, "gap"), _group(gap, SU_ONLY, "gap"), seed),
        },
        "combined_generalises_best": {
            "claim": "CS+SU models beat single-family models on unseen houses",
            "measure": "success: mean of CS_Nxt+SU_PN, CS_Nxt+SU_CR minus mean of the CS-only and SU-only models",
            "difference": _diff(_group(results, COMBINED, "success"), _group(results, CS_ONLY + SU_ONLY, "success"), seed),
        },
        "sil_improves_unseen": {
            "claim": "self-supervised imitation on unseen houses raises success there",
            "measure": "success: SU_CR+SU_RD and SU_PN+SU_RD after SIL minus the same models before SIL",
            "difference": _diff(
                _group(results, [f"{c} + SIL" for c in SIL_COMBINATIONS], "success"),
                _group(results, [c for c in SIL_COMBINATIONS if f"{c} + SIL" in results], "success"), seed,
            ),
        },
        "baseline_vs_random": {
            "claim": "the LSTM baseline beats the random agent",
            "measure": "success: baseline minus random",
            "difference": _diff(_group(results, base, "success"), _group(results, ("random",), "success"), seed),
        },
        "baseline_vs_forward": {
            "claim": "the LSTM baseline beats the forward-only agent",
            "measure": "success: baseline minus forward-only",
            "difference": _diff(_group(results, base, "success"), _group(results, ("forward-only",), "success"), seed),
        },
    }
    return f


def _plot_ppo(curves: dict[str, list[list[dict[str, float]]]], path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), dpi=110)
    for name, runs in curves.items():
        steps = [row["env_steps"] for row in runs[0]]
        for ax, key in zip(axes, ("episode_return", "success")):
            vals = np.array([[row[key] for row in run] for run in runs], dtype=float)
            ax.plot(steps, np.nanmean(vals, axis=0) if np.isfinite(vals).any() else vals[0], marker="o", ms=3, label=name)
    axes[0].set_ylabel("mean episode return (progress + 10 x success)")
    axes[1].set_ylabel("training success rate")
    for ax in axes:
        ax.set_xlabel("environment steps")
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=7, ncol=2)
    fig.suptitle("RoomNav PPO fine-tuning after IL (CS/SU frozen), mean over seeds", fontsize=10)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def _cell(m: dict[str, float] | None, digits: int = 3) -> str:
    if m is None:
        return "-"
    return f"{m['mean']:.{digits}f} [{m['lo']:.{digits}f}, {m['hi']:.{digits}f}]"


def _markdown(report: dict[str, Any]) -> str:
    s = report["summaries"]
    cfg = report["config"]
    lines = [
        "# RoomNav: common sense and semantic understanding",
        "",
        f"`lingonav bench roomnav --size {report['size']}`: {cfg['train_houses']} training houses, {cfg['unseen_houses']} "
        f"val_unseen houses ({cfg['rooms'][0]}-{cfg['rooms'][1]} rooms), {report['episodes']['eval_val_unseen']} evaluation "
        f"episodes x {cfg['seeds']} seeds, step limit {cfg['max_steps']}, turns of {cfg['turn_angle_deg']:g} degrees; inputs: "
        f"three RGB views through the frozen encoder plus a {cfg['depth_bins']}-strip depth free-space profile per view; "
        f"IL {cfg['il_epochs']} epochs on {report['episodes']['demos_kept']} expert episodes (DART noise {cfg['demo_noise']:g}, "
        f"{cfg['il_batch']} episodes per batch), then DAgger {cfg['dagger_iterations']} rounds (beta_i = 0.5^i, "
        f"{cfg['dagger_episodes']} training episodes per round labelled by the expert, {cfg['dagger_epochs']} epochs on the aggregate), "
        f"PPO {cfg['ppo_updates']} updates x {cfg['ppo_envs']} envs x {cfg['ppo_steps']} steps, SIL {cfg['sil_steps']} rounds. "
        f"Wall time {report['wall_seconds'] / 60:.1f} min.",
        "",
        "Mean [95% interval: Wilson score interval for SR and non-stop SR, percentile bootstrap otherwise] over evaluation "
        "episodes pooled across seeds. Models are IL + DAgger then PPO "
        "(rows marked (IL) stop after IL + DAgger; + SIL continues on the val_unseen houses without labels). "
        "Success = stopped in a room of the target type; non-stop = entered one at any step.",
        "",
        "| agent | SR | SPL | non-stop SPL | non-stop SR | steps | SR easy | SR medium | SR hard |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    order = ["random", "forward-only"]
    for c in COMBINATIONS + tuple(f"{c} + SIL" for c in SIL_COMBINATIONS) + tuple(f"{c}{IL_SUFFIX}" for c in COMBINATIONS + ("SU_PN+SU_RD",)):
        if c in s and c not in order:
            order.append(c)
    for name in order:
        m = s[name]
        o = m["overall"]
        lines.append(
            f"| {name} | {_cell(o['success'])} | {_cell(o['spl'])} | {_cell(o['non_stop_spl'])} | {_cell(o['non_stop_success'])} "
            f"| {_cell(o['steps'], 1)} | {_cell(m.get('easy', {}).get('success'))} | {_cell(m.get('medium', {}).get('success'))} "
            f"| {_cell(m.get('hard', {}).get('success'))} |"
        )
    lines += ["", "## The seed's findings on lingonav houses", "",
              "Paired differences per evaluation episode (seed-averaged), 95% bootstrap interval; a finding holds when the interval is above 0.", "",
              "| finding | measure | difference | holds |", "|---|---|---|---|"]  # fmt: skip
    for key, fd in report["findings"].items():
        d = fd["difference"]
        lines.append(f"| {fd['claim']} | {fd['measure']} | {_cell(d)} | {'yes' if d and d['holds'] else 'no'} |")
    emb = report["embeddings"]
    if emb["report"]:
        lines += ["", f"## Room-type embeddings on unseen house {emb['house']}", "",
                  "Correlation of pairwise embedding distances with walkable distances between the house's room types.", "",
                  "| model | state | Spearman | Pearson | Procrustes disparity | pairs |", "|---|---|---|---|---|---|"]  # fmt: skip
        for combo, states in emb["report"].items():
            for state, r in states.items():
                lines.append(f"| {combo} | {state} | {r['spearman']:.3f} | {r['pearson']:.3f} | {r['procrustes_disparity']:.3f} | {r['pairs']} |")
    t = report["timings_seconds"]
    lines += ["", "## Timings", "",
              f"data {t['data']:.0f} s, encoder pre-training {t['encoder']:.0f} s, demonstrations {t['demos']:.0f} s, "
              f"models {t['models']:.0f} s, wall {t['wall']:.0f} s.", "",
              "Figures: `roomnav_ppo.png` (PPO curves), `roomnav_embeddings.png` (embeddings before / after SIL).", ""]  # fmt: skip
    return "\n".join(lines)
