"""``lingonav bench navnf``: the NAV-NF benchmark, with honest perception.

Generates a NAV-NF dataset (procedural houses; feasible/infeasible pairs by the offline
rewriter and the verifier), audits 5% of the infeasible episodes, trains the room recogniser
on the training houses (:class:`lingonav.tasks.navnf_sensors.RoomRecognizer`), measures the
agents' detector against the verifier's on val_unseen views, trains the supervised one-stage
agent and ROAM's room navigator by behaviour cloning on observation features (checkpoints
picked on val_seen), evaluates every agent on val_unseen and writes
``benchmarks/results/navnf.{md,json}`` and ``navnf.png``:

* ``"detector"``: the agents' detector's threshold and its false-positive, false-negative and
  false-discovery rates on the val_unseen viewpoints (:func:`~lingonav.tasks.navnf_sensors.measure_detector`),
  beside the verifier's, and ``same_as_verifier``;
* ``"infeasible_detectable_rate"``: the share of infeasible val_unseen episodes whose
  substituted object the agents' detector reports at some viewpoint of the target room (with
  that episode's own detector draws): how often hallucination is possible;
* ``"room_recognizer"``: its top-1 accuracy on val_unseen viewpoints and candidate views;
* the comparison table (Coverage, reach and explore lengths, Reach SR, Found SR, R&F SR, Reach
  SPL, R&F SPL; 95% intervals: Wilson for the rates, percentile bootstrap for the rest), each
  agent marked ``privileged`` and with its ``llm`` (``"none"``, ``"rule planner"`` or a model);
* the ablation (one stage vs two stages, without vs with FREE) and the same agents on the
  feasible episodes alone, scored as ObjectNav (SR, SPL);
* ``"findings"``: each of the NAV-NF paper's findings as a paired difference between two agents
  on the same episodes with a 95% cluster-bootstrap interval over houses
  (:func:`~lingonav.evaluation.navnf_metrics.paired_cluster_difference`) and a verdict:
  ``holds``, ``reversed`` or ``undecided``.

Sizes: ``--size small`` (24 houses, 6 pairs, 8 epochs), ``default`` (100 houses, 8 pairs, 12
epochs), ``full`` (200, 12, 25); ``--houses`` / ``--pairs`` / ``--epochs`` override (the
result's ``size`` says ``custom`` then). The NAV-NF paper's protocol, as options (defaults
unchanged): ``--rf-spl-over all`` reports R&F SPL averaged over all N episodes (the paper's eq.
3.2) instead of the infeasible ones (default; the JSON holds both); ``--explore-targets
original_object`` makes the landmark tour visit the viewpoints that see the original object
(Algorithm 1; default ``landmark``); ``--explore-start path_end`` starts the explore path's
search at the end of the whole reference path (Algorithm 3; default ``reach_end``, the first
viewpoint in the room); see :class:`lingonav.tasks.navnf.NavNFConfig`.

The LLM path (off by default: without a server the run and its tables are unchanged, and every
rule-based text planner is labelled ``"rule planner (no LLM)"``): ``--llm-url URL --llm-model
NAME`` (any OpenAI-compatible chat server; the API key from the environment variable named by
``--llm-api-key-env``, default ``LINGONAV_LLM_API_KEY`` / ``OPENAI_API_KEY``; ``--llm`` alone
takes the URL and model from ``LINGONAV_LLM_BASE_URL`` / ``LINGONAV_LLM_MODEL``) adds the agents
of ``--llm-agents``: ``navgpt`` (``llm_only_server``, the NavGPT-style LLM-only agent) and
``roam`` (``roam_llm``, ROAM with the LLM as its stage 2), with ``--llm-fallback`` as the safe
action after a step without a valid answer and ``--llm-history`` earlier steps in each prompt.
``--llm-record FILE`` saves every request/response (JSONL); ``--llm-replay FILE`` answers from
such a file with no server (the URL and model default to the recorded ones; a request the file
does not hold stops the run, naming it). The result's ``"llm"`` says what was run, and each LLM
agent's entry in ``"agents"`` has its steps, fallbacks and the client's failures by kind.

The Set-of-Mark VLM baseline (off by default; absent from the tables without a server, and the
result's ``"vlm"`` says why): ``--vlm-url URL --vlm-model NAME`` (an OpenAI-compatible vision
server; key from the environment variable named by ``--vlm-api-key-env``, default
``LINGONAV_VLM_API_KEY``, then the LLM's) runs ``som_vlm``
(:class:`lingonav.agents.som_vlm.SetOfMarkVLMAgent`: numbered marks on the candidate views, the
agents' detector's boxes, one mark or NOT_FOUND per step) with the candidate-view sensor on for
it alone; ``--vlm-record`` / ``--vlm-replay`` as for the LLM, ``--vlm-fallback`` its safe action.

``"audit"`` holds the verifier's audit and ``"rewrite_audit"``, the independent checks of every
infeasible rewrite (:mod:`lingonav.datasets.navnf_audit`: the new object in the room's
annotations, the verb phrase unreadable, the verb not fitting the object); ``lingonav data
audit-navnf WORK --out DIR`` writes the sample for human rating.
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
    ("llm_only", "LLM-only (rule planner, no LLM)", "1"),
    ("llm_only_server", "NavGPT-style LLM-only (LLM server)", "1"),
    ("som_vlm", "Set-of-Mark VLM (VLM server)", "1"),
    ("roam_no_free", "ROAM without FREE", "2"),
    ("roam", "ROAM", "2"),
    ("roam_llm", "ROAM, LLM stage 2 (LLM server)", "2"),
    ("roam_oracle", "ROAM (oracle perception)", "2"),
    ("expert", "Expert (reference paths)", "-"),
)
COLUMNS = (
    ("coverage", "Coverage"), ("reach_length", "Reach len (m)"), ("explore_length", "Explore len (m)"),
    ("reach_sr", "Reach SR"), ("found_sr", "Found SR"), ("reach_found_sr", "R&F SR"),
    ("reach_spl", "Reach SPL"), ("reach_found_spl", "R&F SPL"),
)  # fmt: skip
#: ``--size`` presets: houses, pairs per house, epochs.
SIZES = {"small": (24, 6, 8), "default": (100, 8, 12), "full": (200, 12, 25)}
#: Non-privileged single-stage agents ROAM is compared with.
SINGLE_STAGE = ("random", "always_not_found", "supervised", "llm_only")
#: The paper's findings: (key, statement, agent a, agents b, metric, direction: +1 a > b, -1 a < b).
FINDINGS = (
    ("roam_best_rf_sr", "ROAM has the best R&F SR (above every single-stage agent)", "roam", SINGLE_STAGE, "reach_found_sr", 1),
    ("roam_best_rf_spl", "ROAM has the best R&F SPL (above every single-stage agent)", "roam", SINGLE_STAGE, "reach_found_spl", 1),
    ("llm_only_fails_to_reach", "The LLM-only agent reaches the target room less often than ROAM", "llm_only", ("roam",), "reach_sr", -1),
    ("supervised_under_explores", "The supervised agent covers less of the room than ROAM", "supervised", ("roam",), "coverage", -1),
    ("free_improves_coverage", "FREE improves ROAM's coverage", "roam", ("roam_no_free",), "coverage", 1),
    # Only when the LLM agents ran (--llm-url / --llm-replay):
    ("llm_server_fails_to_reach", "The NavGPT-style LLM agent reaches the target room less often than ROAM", "llm_only_server",
     ("roam",), "reach_sr", -1),
    ("roam_llm_best_rf_sr", "ROAM with the LLM stage 2 has the best R&F SR (above every single-stage agent)", "roam_llm",
     SINGLE_STAGE, "reach_found_sr", 1),
    # Only when the Set-of-Mark VLM ran (--vlm-url / --vlm-replay):
    ("som_vlm_fails_to_reach", "The Set-of-Mark VLM agent reaches the target room less often than ROAM", "som_vlm", ("roam",),
     "reach_sr", -1),
)  # fmt: skip
#: ``--llm-agents`` names and the result keys they run as.
LLM_AGENTS = {"navgpt": "llm_only_server", "roam": "roam_llm"}


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--size", choices=sorted(SIZES), default="default", help="preset size (default: default)")
    parser.add_argument("--houses", type=int, default=None, help="houses (overrides --size)")
    parser.add_argument("--pairs", type=int, default=None, help="feasible/infeasible pairs per house (overrides --size)")
    parser.add_argument("--epochs", type=int, default=None, help="training epochs per model (overrides --size)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--full", action="store_true", help="same as --size full")
    parser.add_argument("--rf-spl-over", choices=("infeasible", "all"), default="infeasible",
                        help="episodes R&F SPL averages over: infeasible (default) or all N (paper eq. 3.2)")  # fmt: skip
    parser.add_argument("--explore-targets", choices=("landmark", "original_object"), default="landmark",
                        help="viewpoints the landmark tour visits: those seeing the landmark (default) or the original "
                             "object (paper Algorithm 1)")  # fmt: skip
    parser.add_argument("--explore-start", choices=("reach_end", "path_end"), default="reach_end",
                        help="where the explore path's search starts: the first viewpoint in the room (default) or the "
                             "end of the whole reference path (paper Algorithm 3)")  # fmt: skip
    g = parser.add_argument_group("LLM path (off unless --llm, --llm-url or --llm-replay is given)")
    g.add_argument("--llm", action="store_true",
                   help="run the LLM agents on the server of LINGONAV_LLM_BASE_URL / LINGONAV_LLM_MODEL")
    g.add_argument("--llm-url", default=None, help="base URL of an OpenAI-compatible chat server (e.g. http://127.0.0.1:8080/v1)")
    g.add_argument("--llm-model", default=None, help="model name the server serves (default: LINGONAV_LLM_MODEL, or the replayed one)")
    g.add_argument("--llm-api-key-env", default=None, metavar="VAR",
                   help="environment variable holding the API key (default: LINGONAV_LLM_API_KEY, then OPENAI_API_KEY; "
                        "local servers need none)")
    g.add_argument("--llm-agents", default="navgpt,roam",
                   help="comma-separated LLM agents: navgpt (NavGPT-style LLM-only), roam (ROAM, LLM stage 2); default both")
    g.add_argument("--llm-fallback", choices=("rule", "not_found"), default="rule",
                   help="safe action after a step without a valid answer: the rule planner's action (default) or NOT_FOUND")
    g.add_argument("--llm-history", type=int, default=12, help="earlier steps shown in each prompt (default 12)")
    g.add_argument("--llm-retries", type=int, default=None, help="extra attempts after a failed request (default: LINGONAV_LLM_RETRIES or 2)")
    g.add_argument("--llm-timeout", type=float, default=None, help="seconds per request (default: LINGONAV_LLM_TIMEOUT or 30)")
    rr = g.add_mutually_exclusive_group()
    rr.add_argument("--llm-record", default=None, metavar="FILE", help="save every request/response to FILE (JSONL)")
    rr.add_argument("--llm-replay", default=None, metavar="FILE", help="answer from a --llm-record FILE, no server contacted")
    v = parser.add_argument_group("Set-of-Mark VLM baseline (off unless --vlm-url or --vlm-replay is given)")
    v.add_argument("--vlm-url", default=None, help="base URL of an OpenAI-compatible vision chat server (e.g. http://127.0.0.1:8000/v1)")
    v.add_argument("--vlm-model", default=None, help="vision model name the server serves (default: the replayed one)")
    v.add_argument("--vlm-api-key-env", default=None, metavar="VAR",
                   help="environment variable holding the API key (default: LINGONAV_VLM_API_KEY, then LINGONAV_LLM_API_KEY / "
                        "OPENAI_API_KEY; local servers need none)")  # fmt: skip
    v.add_argument("--vlm-fallback", choices=("rule", "not_found"), default="rule",
                   help="safe action after a step without a valid answer: the rule planner's action (default) or NOT_FOUND")
    v.add_argument("--vlm-retries", type=int, default=None, help="extra attempts after a failed request (default 2)")
    v.add_argument("--vlm-timeout", type=float, default=None, help="seconds per request (default 60)")
    vr = v.add_mutually_exclusive_group()
    vr.add_argument("--vlm-record", default=None, metavar="FILE", help="save every request/response to FILE (JSONL; images beside it)")
    vr.add_argument("--vlm-replay", default=None, metavar="FILE", help="answer from a --vlm-record FILE, no server contacted")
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
    from lingonav.metrics.core import spl, summarize_many

    feas = [r for r in records if r["feasible"]]
    sr = np.array([float(r["answer"] == "stop" and r["terms"]["correct"]) for r in feas])
    length = np.array([r["metrics"]["path_length"] for r in feas])
    ref = np.array([episodes[r["episode_id"]].distance for r in feas])
    out = summarize_many({"sr": sr, "spl": np.asarray(spl(sr, ref, length), dtype=float)}, n_boot=n_boot, seed=seed,
                         method={"sr": "wilson", "spl": "bootstrap"})  # fmt: skip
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


def infeasible_detectable_rate(episodes: list[Any], scenes: dict[str, Any], sensors: Any) -> dict[str, Any]:
    """Share of the infeasible ``episodes`` whose substituted object the agents' detector reports at
    some viewpoint of the target room, with each episode's own detector draws (what an agent
    walking the room would see)."""
    from lingonav.tasks.navnf_sensors import AgentDetector

    det = AgentDetector(sensors.detector, sensors.camera, sensors.free)
    inf = [e for e in episodes if not e.feasible]
    hits = []
    for e in inf:
        scene = scenes[e.scene_id]
        g = scene.navgraph
        hits.append(any(e.object_name in det.detect(scene, g.index(n), e.episode_id).names for n in e.room_nodes))
    return {"rate": float(np.mean(hits)) if hits else float("nan"), "episodes": len(inf), "detectable": int(sum(hits)),
            "examples": [e.episode_id for e, h in zip(inf, hits) if h][:10]}  # fmt: skip


def _paired(terms_a: list[dict[str, Any]], terms_b: list[dict[str, Any]], clusters: list[str], metric: str, **kw: Any) -> Any:
    """:func:`~lingonav.evaluation.navnf_metrics.paired_cluster_difference`, with a NaN interval
    (so: undecided) when the episodes come from fewer than two houses."""
    from lingonav.evaluation.navnf_metrics import (
        navnf_metrics,
        paired_cluster_difference,
    )
    from lingonav.metrics.core import MetricSummary

    if len(set(clusters)) < 2:
        over = kw.get("rf_spl_over", "infeasible")
        diff = navnf_metrics(terms_a, over)[metric] - navnf_metrics(terms_b, over)[metric]
        return MetricSummary(float(diff), float("nan"), float("nan"), "cluster_bootstrap")
    return paired_cluster_difference(terms_a, terms_b, clusters, metric, **kw)


def findings(per_episode_terms: dict[str, list[dict[str, Any]]], clusters: list[str], *, n_boot: int, seed: int,
             rf_spl_over: str) -> dict[str, Any]:  # fmt: skip
    """Each paper finding (:data:`FINDINGS`) decided by paired cluster-bootstrap differences."""
    from lingonav.evaluation.navnf_metrics import verdict

    out: dict[str, Any] = {}
    for key, statement, a, bs, metric, direction in FINDINGS:
        if a not in per_episode_terms or any(b not in per_episode_terms for b in bs):
            continue
        comps = []
        for b in bs:
            d = _paired(per_episode_terms[a], per_episode_terms[b], clusters, metric, n_boot=n_boot, seed=seed, rf_spl_over=rf_spl_over)
            comps.append({"a": a, "b": b, "difference": d.mean, "lo": d.lo, "hi": d.hi, "verdict": verdict(d, direction)})
        verdicts = [c["verdict"] for c in comps]
        overall = "reversed" if "reversed" in verdicts else "holds" if all(v == "holds" for v in verdicts) else "undecided"
        # The headline comparison: the hardest one (the smallest difference in the finding's direction).
        head = min(comps, key=lambda c: direction * c["difference"])
        out[key] = {
            "statement": statement, "metric": metric, "direction": "a > b" if direction > 0 else "a < b",
            "a": a, "b": head["b"], "difference": head["difference"], "interval": [head["lo"], head["hi"]],
            "verdict": overall, "comparisons": comps, "method": "paired cluster bootstrap over houses, 95%",
        }
        # The same finding with ROAM's oracle perception in ROAM's place (same run, same episodes).
        swap = {"roam": "roam_oracle"}
        if key != "free_improves_coverage" and "roam_oracle" in per_episode_terms and ("roam" == a or "roam" in bs):
            oa, obs_ = swap.get(a, a), [swap.get(b, b) for b in bs]
            ov = [verdict(_paired(per_episode_terms[oa], per_episode_terms[b], clusters, metric, n_boot=n_boot, seed=seed,
                                  rf_spl_over=rf_spl_over), direction) for b in obs_]  # fmt: skip
            out[key]["verdict_with_oracle_roam"] = "reversed" if "reversed" in ov else "holds" if all(x == "holds" for x in ov) else "undecided"
    return out


def llm_setup(args: argparse.Namespace) -> dict[str, Any] | None:
    """The LLM options resolved (``config``, the shared record/replay ``log``, the agent keys to
    run), or ``None`` when the LLM path is off (no ``--llm``, ``--llm-url`` or ``--llm-replay``)."""
    from lingonav.errors import OptionError

    if not (args.llm or args.llm_url or args.llm_replay):
        for flag, v in (("--llm-record", args.llm_record), ("--llm-model", args.llm_model)):
            if v:
                raise OptionError(flag, "needs the LLM path: give --llm-url (or --llm, or --llm-replay)")
        return None
    from lingonav.language.chatlog import ChatLog, resolve_llm_config

    names = [n.strip() for n in str(args.llm_agents).split(",") if n.strip()]
    bad = [n for n in names if n not in LLM_AGENTS]
    if bad or not names:
        raise OptionError("--llm-agents", f"expected a comma-separated subset of {sorted(LLM_AGENTS)}, got {args.llm_agents!r}")
    if args.llm_history < 0:
        raise OptionError("--llm-history", f"must be >= 0, got {args.llm_history}")
    over: dict[str, Any] = {}
    if args.llm_retries is not None:
        over["retries"] = args.llm_retries
    if args.llm_timeout is not None:
        over["timeout"] = args.llm_timeout
    if args.llm_replay:
        log = ChatLog.replay(args.llm_replay)
        config = resolve_llm_config(args.llm_url, args.llm_model, api_key_env=args.llm_api_key_env, log=log, **over)
    else:
        config = resolve_llm_config(args.llm_url, args.llm_model, api_key_env=args.llm_api_key_env, **over)
        log = ChatLog.record(args.llm_record) if args.llm_record else None
    return {"config": config, "log": log, "agents": [LLM_AGENTS[n] for n in dict.fromkeys(names)]}


def vlm_setup(args: argparse.Namespace) -> dict[str, Any] | None:
    """The Set-of-Mark VLM options resolved (``config``, the record/replay ``log``), or ``None``
    when no ``--vlm-url`` / ``--vlm-replay`` was given."""
    import os

    from lingonav.errors import OptionError

    if not (args.vlm_url or args.vlm_replay):
        for flag, val in (("--vlm-record", args.vlm_record), ("--vlm-model", args.vlm_model), ("--vlm-api-key-env", args.vlm_api_key_env)):
            if val:
                raise OptionError(flag, "needs the VLM baseline: give --vlm-url (or --vlm-replay)")
        return None
    from lingonav.language.chatlog import ChatLog, resolve_llm_config

    over: dict[str, Any] = {}
    if args.vlm_retries is not None:
        over["retries"] = args.vlm_retries
    if args.vlm_timeout is not None:
        over["timeout"] = args.vlm_timeout
    key_env = args.vlm_api_key_env or ("LINGONAV_VLM_API_KEY" if os.environ.get("LINGONAV_VLM_API_KEY") else None)
    if args.vlm_replay:
        log = ChatLog.replay(args.vlm_replay)
        config = resolve_llm_config(args.vlm_url, args.vlm_model, api_key_env=key_env, log=log, key_flag="--vlm-api-key-env", **over)
    else:
        if not args.vlm_model:
            raise OptionError("--vlm-model", "give the vision model's name (the server's model id)")
        over.setdefault("timeout", 60.0)
        config = resolve_llm_config(args.vlm_url, args.vlm_model, api_key_env=key_env, key_flag="--vlm-api-key-env", **over)
        log = ChatLog.record(args.vlm_record) if args.vlm_record else None
    return {"config": config, "log": log, "agents": ["som_vlm"]}


def _vlm_summary(vlm: dict[str, Any] | None) -> dict[str, Any]:
    """The result's ``"vlm"``: whether the Set-of-Mark VLM baseline ran (and on what), or why not."""
    if vlm is None:
        return {"enabled": False, "agents": [], "reason": "no --vlm-url / --vlm-replay given: the Set-of-Mark VLM baseline "
                "(som_vlm) needs an OpenAI-compatible vision server and was not run"}  # fmt: skip
    c, log = vlm["config"], vlm["log"]
    return {"enabled": True, "server": c.base_url, "model": c.model, "agents": vlm["agents"], "retries": c.retries,
            "timeout_s": c.timeout, "temperature": c.temperature, "log": log.report() if log is not None else None}  # fmt: skip


def _vlm_flags(args: argparse.Namespace) -> str:
    """The VLM options of the command line, as given (never the key)."""
    out = ""
    for flag, val in (("--vlm-url", args.vlm_url), ("--vlm-model", args.vlm_model), ("--vlm-api-key-env", args.vlm_api_key_env),
                      ("--vlm-record", args.vlm_record), ("--vlm-replay", args.vlm_replay)):  # fmt: skip
        if val:
            out += f" {flag} {val}"
    if out:
        for flag, val, default in (("--vlm-fallback", args.vlm_fallback, "rule"), ("--vlm-retries", args.vlm_retries, None),
                                   ("--vlm-timeout", args.vlm_timeout, None)):  # fmt: skip
            if val != default:
                out += f" {flag} {val}"
    return out


def _llm_flags(args: argparse.Namespace) -> str:
    """The LLM options of the command line, as given (never the key)."""
    out = " --llm" if args.llm else ""
    for flag, v in (("--llm-url", args.llm_url), ("--llm-model", args.llm_model), ("--llm-api-key-env", args.llm_api_key_env),
                    ("--llm-record", args.llm_record), ("--llm-replay", args.llm_replay)):  # fmt: skip
        if v:
            out += f" {flag} {v}"
    if out:
        for flag, v, default in (("--llm-agents", args.llm_agents, "navgpt,roam"), ("--llm-fallback", args.llm_fallback, "rule"),
                                 ("--llm-history", args.llm_history, 12), ("--llm-retries", args.llm_retries, None),
                                 ("--llm-timeout", args.llm_timeout, None)):  # fmt: skip
            if v != default:
                out += f" {flag} {v}"
    return out


def _previous(out_dir: Path) -> dict[str, Any] | None:
    """Headline numbers of the result file this run replaces (to report what moved)."""
    p = out_dir / "navnf.json"
    if not p.exists():
        return None
    try:
        old = json.loads(p.read_text())
    except (OSError, ValueError):
        return None
    rows = {k: {m: v[m]["mean"] for m in ("reach_sr", "found_sr", "reach_found_sr", "reach_found_spl", "coverage") if m in v}
            for k, v in old.get("val_unseen", {}).items()}  # fmt: skip
    return {"command": old.get("command"), "size": old.get("size", "default"), "perception": old.get("perception", "privileged (verifier detector, ground-truth rooms, global paths)"), "val_unseen": rows}


def run(args: argparse.Namespace) -> int:
    from lingonav.agents.baselines import ExpertAgent
    from lingonav.agents.navnf_agents import (
        AlwaysNotFoundAgent,
        LLMNavNFAgent,
        OracleROAMAgent,
        RandomNavNFAgent,
        ROAMAgent,
        SupervisedNavNFAgent,
        agent_llm,
    )
    from lingonav.agents.som_vlm import (
        SetOfMarkVLMAgent,
        wants_candidate_views,
        with_candidate_views,
    )
    from lingonav.datasets.navnf import (
        NavNFDatasetSpec,
        generate_navnf,
        write_navnf_dataset,
    )
    from lingonav.datasets.navnf_audit import audit_rewrites, check_rewrites
    from lingonav.evaluation.navnf_metrics import summarize_navnf
    from lingonav.language.verifier import audit
    from lingonav.tasks.loop import describe_agent
    from lingonav.tasks.navnf import NavNFConfig
    from lingonav.tasks.navnf_sensors import (
        NavNFSensorConfig,
        RoomRecognizer,
        measure_detector,
    )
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
    llm = llm_setup(args)  # before any work: bad LLM options fail at once
    vlm = vlm_setup(args)
    size = "full" if args.full else args.size
    h0, p0, e0 = SIZES[size]
    houses, pairs, epochs = args.houses or h0, args.pairs or p0, args.epochs or e0
    if (houses, pairs, epochs) != (h0, p0, e0):
        size = "custom"
    out = Path(args.out)
    previous = _previous(out)
    t_start = time.perf_counter()
    timings: dict[str, float] = {}

    t0 = time.perf_counter()
    spec = NavNFDatasetSpec(houses=houses, pairs_per_house=pairs, val_seen_pairs=max(1, pairs // 4), seed=args.seed)
    build = NavNFConfig(explore_targets=args.explore_targets, explore_start=args.explore_start)
    splits, scenes, stats = generate_navnf(spec, config=build)
    write_navnf_dataset(args.work, splits, scenes, {"spec": asdict(spec), "stats": asdict(stats),
                                                    "build": {"explore_targets": build.explore_targets, "explore_start": build.explore_start}})
    timings["dataset"] = time.perf_counter() - t0
    counts = {k: len(v) for k, v in splits.items()}
    con.print(f"[bold]NAV-NF dataset[/]: {houses} houses, {counts} episodes, {stats}  ({timings['dataset']:.1f} s)")

    t0 = time.perf_counter()
    rep = audit([e for v in splits.values() for e in v], scenes, fraction=0.05, seed=args.seed)
    rewrite_audit = audit_rewrites(check_rewrites([e for v in splits.values() for e in v], scenes))
    timings["audit"] = time.perf_counter() - t0

    train, val_seen, val_unseen = splits["train"], splits["val_seen"], splits["val_unseen"]
    train_scenes = [scenes[s] for s in sorted({e.scene_id for e in train})]
    unseen_scenes = [scenes[s] for s in sorted({e.scene_id for e in val_unseen})]
    t0 = time.perf_counter()
    recognizer = RoomRecognizer.train(train_scenes)
    sensors = NavNFSensorConfig(recognizer=recognizer)
    rec_acc = recognizer.accuracy(unseen_scenes) | {"trained_on_houses": len(train_scenes)}
    timings["room_recognizer"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    det = measure_detector(unseen_scenes, sensors.detector, camera=sensors.camera)
    detectable = infeasible_detectable_rate(val_unseen, scenes, sensors)
    timings["detector_measurement"] = time.perf_counter() - t0
    con.print(f"room recogniser (val_unseen): viewpoints {rec_acc['viewpoint_accuracy']:.3f}, candidates "
              f"{rec_acc['candidate_accuracy']:.3f}; detector FP {det['false_positive_rate']:.4f}, FN "
              f"{det['false_negative_rate']:.3f}, FDR {det['false_discovery_rate']:.3f}; infeasible detectable "
              f"{detectable['rate']:.3f} of {detectable['episodes']}")  # fmt: skip

    t0 = time.perf_counter()
    cfg = NavNFTrainConfig(epochs=epochs, seed=args.seed)
    reach_demos = collect_demonstrations(train, scenes, stage="reach", sensors=sensors)
    full_demos = collect_demonstrations(train, scenes, stage="full", sensors=sensors)
    timings["demonstrations"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    navigator, nav_log = train_scorer(
        reach_demos, NavNFTrainConfig(**{**asdict(cfg), "scorer": cfg.scorer, "select_metric": "reach_sr"}),
        rollout_metric(lambda m: ROAMAgent(m), val_seen, scenes, "reach_sr", sensors=sensors),
    )  # fmt: skip
    timings["train_navigator"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    supervised, sup_log = train_scorer(
        full_demos, cfg, rollout_metric(lambda m: SupervisedNavNFAgent(m), val_seen, scenes, "reach_found_sr", sensors=sensors)
    )
    timings["train_supervised"] = time.perf_counter() - t0

    agents: dict[str, Any] = {
        "random": RandomNavNFAgent(seed=args.seed),
        "always_not_found": AlwaysNotFoundAgent(seed=args.seed),
        "supervised": SupervisedNavNFAgent(supervised, seed=args.seed),
        "llm_only": LLMNavNFAgent(seed=args.seed),
        "roam_no_free": ROAMAgent(navigator, seed=args.seed, use_free=False),
        "roam": ROAMAgent(navigator, seed=args.seed, use_free=True),
        "roam_oracle": OracleROAMAgent(navigator, seed=args.seed),
        "expert": ExpertAgent(),
    }
    if llm is not None:
        kw = {"llm_config": llm["config"], "chat_log": llm["log"], "fallback": args.llm_fallback, "history_steps": args.llm_history}
        if "llm_only_server" in llm["agents"]:
            agents["llm_only_server"] = LLMNavNFAgent(seed=args.seed, planner="llm", **kw)
        if "roam_llm" in llm["agents"]:
            agents["roam_llm"] = ROAMAgent(navigator, seed=args.seed, use_free=True, stage2="llm", **kw)
        con.print(f"LLM agents {llm['agents']} on {llm['config'].base_url} ({llm['config'].model})"
                  + (f", {llm['log'].mode} {llm['log'].path}" if llm["log"] is not None else ""))  # fmt: skip
    if vlm is not None:
        agents["som_vlm"] = SetOfMarkVLMAgent(seed=args.seed, vlm_config=vlm["config"], chat_log=vlm["log"], fallback=args.vlm_fallback)
        con.print(f"Set-of-Mark VLM on {vlm['config'].base_url} ({vlm['config'].model})"
                  + (f", {vlm['log'].mode} {vlm['log'].path}" if vlm["log"] is not None else ""))  # fmt: skip
    else:
        con.print("Set-of-Mark VLM baseline not run: " + _vlm_summary(None)["reason"])
    by_id = {e.episode_id: e for e in val_unseen}
    clusters = [e.scene_id for e in val_unseen]
    summaries: dict[str, dict[str, Any]] = {}
    feasible_tables: dict[str, dict[str, dict[str, float]]] = {}
    per_episode: dict[str, list[dict[str, Any]]] = {}
    agent_info: dict[str, dict[str, Any]] = {}
    for key, agent in agents.items():
        t0 = time.perf_counter()
        # the candidate views are rendered only for an agent that asks for them (the Set-of-Mark VLM)
        recs = rollout(agent, val_unseen, scenes, sensors=with_candidate_views(sensors) if wants_candidate_views(agent) else sensors)
        timings[f"eval_{key}"] = time.perf_counter() - t0
        terms = [r["terms"] for r in recs]
        summaries[key] = {k: v.to_dict() for k, v in summarize_navnf(terms, n_boot=args.boot, seed=args.seed, rf_spl_over=args.rf_spl_over).items()}
        other = "all" if args.rf_spl_over == "infeasible" else "infeasible"
        summaries[key][f"reach_found_spl_over_{other}"] = summarize_navnf(terms, n_boot=args.boot, seed=args.seed, rf_spl_over=other)["reach_found_spl"].to_dict()
        feasible_tables[key] = _feasible_objectnav(recs, by_id, args.boot, args.seed)
        per_episode[key] = [{"episode_id": r["episode_id"], "answer": r["answer"], **r["terms"]} for r in recs]
        d = describe_agent(agent)
        agent_info[key] = {"name": d["name"], "privileged": d["privileged"], "privileged_inputs": d["privileged_inputs"],
                           "llm": agent_llm(agent)}  # fmt: skip
        if getattr(agent, "llm_planner", None) is not None:
            agent_info[key] |= {"llm_report": agent.chat.report(), "llm_steps": agent.llm_planner.stats.to_dict(),
                                "fallbacks": agent.fallbacks, "fallback": agent.llm_planner.fallback,
                                "history_steps": agent.llm_planner.history_steps}  # fmt: skip
            con.print(f"{key}: {agent.chat.summary_line()}; {agent.fallbacks} safe actions ({agent.llm_planner.fallback})")
    timings["evaluation"] = sum(v for k, v in timings.items() if k.startswith("eval_"))
    found = findings(per_episode, clusters, n_boot=args.boot, seed=args.seed, rf_spl_over=args.rf_spl_over)
    gap = _paired(per_episode["roam_oracle"], per_episode["roam"], clusters, "reach_found_sr", n_boot=args.boot, seed=args.seed)
    timings["total"] = time.perf_counter() - t_start
    out.mkdir(parents=True, exist_ok=True)
    payload = {
        "benchmark": "navnf",
        "command": "lingonav bench navnf" + (f" --size {args.size}" if args.size != "default" and not args.full else "")
        + (" --full" if args.full else "") + (f" --houses {args.houses}" if args.houses else "")
        + (f" --pairs {args.pairs}" if args.pairs else "") + (f" --epochs {args.epochs}" if args.epochs else "")
        + (f" --rf-spl-over {args.rf_spl_over}" if args.rf_spl_over != "infeasible" else "")
        + (f" --explore-targets {args.explore_targets}" if args.explore_targets != "landmark" else "")
        + (f" --explore-start {args.explore_start}" if args.explore_start != "reach_end" else "") + _llm_flags(args)
        + _vlm_flags(args),
        "size": size,
        "perception": "honest: agents' own detector and a learned room recogniser; planning on the observed subgraph",
        "machine": {"platform": platform.platform(), "python": platform.python_version()},
        "config": {"houses": houses, "pairs_per_house": pairs, "epochs": epochs, "seed": args.seed, "bootstrap": args.boot,
                   "rf_spl_over": args.rf_spl_over, "explore_targets": build.explore_targets, "explore_start": build.explore_start,
                   "detector": asdict(sensors.detector), "camera": asdict(sensors.camera), "work": str(args.work)},
        "dataset": {"counts": counts, "build_stats": asdict(stats)},
        "audit": rep.to_dict(),
        "rewrite_audit": rewrite_audit,
        "detector": {"threshold": det["threshold"], "false_positive_rate": det["false_positive_rate"],
                     "false_negative_rate": det["false_negative_rate"], "false_discovery_rate": det["false_discovery_rate"],
                     "same_as_verifier": det["same_as_verifier"], "measured_on": f"val_unseen, {det['viewpoints']} viewpoints",
                     "counts": {k: det[k] for k in ("absent_queries", "positives", "detections")}, "verifier": det["verifier"]},
        "infeasible_detectable_rate": detectable["rate"],
        "infeasible_detectable": detectable,
        "room_recognizer": rec_acc,
        "agents": agent_info,
        "llm": _llm_summary(llm),
        "vlm": _vlm_summary(vlm),
        "training": {"navigator": log_rows(nav_log), "supervised": log_rows(sup_log),
                     "reach_steps": len(reach_demos), "full_steps": len(full_demos)},  # fmt: skip
        "val_unseen": summaries,
        "feasible_objectnav": feasible_tables,
        "findings": found,
        "infeasible_answers": {k: {a: sum(1 for r in v if not r["feasible"] and r["answer"] == a) for a in ("not_found", "stop", "none")}
                               for k, v in per_episode.items()},
        "perception_gap": {"metric": "reach_found_sr", "a": "roam_oracle", "b": "roam", "difference": gap.mean, "interval": [gap.lo, gap.hi]},
        "previous_run": previous,
        "timings_s": timings,
        "episodes": per_episode,
    }
    if llm is not None and llm["log"] is not None:
        llm["log"].close()
    if vlm is not None and vlm["log"] is not None:
        vlm["log"].close()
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
    for k, f in found.items():
        con.print(f"{k}: {f['verdict']} ({f['a']} - {f['b']} {f['metric']} {f['difference']:+.3f} [{f['interval'][0]:+.3f}, {f['interval'][1]:+.3f}])")
    con.print(f"wrote {out / 'navnf.md'}, {out / 'navnf.json'}, {out / 'navnf.png'} in {timings['total']:.0f} s")
    return 0


def _llm_summary(llm: dict[str, Any] | None) -> dict[str, Any]:
    """The result's ``"llm"``: what LLM path ran (or that none did, and why)."""
    if llm is None:
        return {"enabled": False, "agents": [], "reason": "no --llm-url / --llm / --llm-replay given: no LLM agent was run; "
                "the text planners are the rule planner (no LLM)"}  # fmt: skip
    c, log = llm["config"], llm["log"]
    return {"enabled": True, "server": c.base_url, "model": c.model, "agents": llm["agents"], "retries": c.retries,
            "timeout_s": c.timeout, "temperature": c.temperature, "log": log.report() if log is not None else None}  # fmt: skip


def _markdown(p: dict[str, Any]) -> str:
    s = p["val_unseen"]
    info = p["agents"]
    n_unseen = p["dataset"]["counts"]["val_unseen"]
    d = p["detector"]
    v = d["verifier"]
    r = p["room_recognizer"]
    over = p["config"]["rf_spl_over"]
    lines = [
        "# NAV-NF benchmark",
        "",
        f"`{p['command']}` -- size **{p['size']}**: {p['config']['houses']} procedural houses, {p['config']['pairs_per_house']} "
        f"feasible/infeasible pairs per house, {p['config']['epochs']} epochs; episodes per split {p['dataset']['counts']}. "
        f"Wall time {p['timings_s']['total']:.0f} s on a shared 2-core CPU machine ({p['machine']['platform']}).",
        "",
        f"All numbers are on **val_unseen** ({n_unseen} episodes, half infeasible, in houses never trained on), "
        "mean [95% interval: Wilson score interval for the rates Reach SR, Found SR, R&F SR and ObjectNav SR; percentile "
        "bootstrap for the other metrics, episodes resampled within feasible / infeasible]. "
        "Definitions: `lingonav.evaluation.navnf_metrics` (Coverage and explore length are over the infeasible "
        f"episodes, R&F SPL over the {'infeasible episodes' if over == 'infeasible' else 'all N episodes (paper eq. 3.2)'}; "
        "R&F SR over all, a correct answer being NOT_FOUND on infeasible and STOP at the object on feasible ones). "
        f"Reference explore paths: landmark tours over the room's viewpoints that see the "
        f"{'original object (paper Algorithm 1)' if p['config'].get('explore_targets') == 'original_object' else 'landmark (default)'}; "
        f"the search starts at {'the end of the whole reference path (paper Algorithm 3)' if p['config'].get('explore_start') == 'path_end' else 'the first viewpoint in the room (default)'}.",
        "",
        "**Perception is honest now.** Every agent but the two marked privileged sees only the NAV-NF task's sensors "
        "(`lingonav.tasks.navnf_sensors`): the instruction, its viewpoint and candidates (ids, headings, distances, FREE "
        "from depth), the agents' own detector -- a separate, imperfect model with per-class confusions, distance- and "
        "occlusion-dependent misses, score noise and threshold "
        f"{d['threshold']} (the verifier's: {v['threshold']}) -- and a room recogniser trained on the training houses' "
        "rendered views (no ground-truth room label). Agents plan only on the subgraph they have observed. "
        "`ROAM (oracle perception)` keeps the old privileged perception (ground-truth rooms, the verifier's detector, "
        "global shortest paths) as the upper baseline.",
        "",
        "## Perception, measured",
        "",
        "| sensor | measurement (val_unseen) | task sensor | verifier / ground truth |",
        "|---|---|---|---|",
        f"| detector | threshold | {d['threshold']} | {v['threshold']} |",
        f"| | false-positive rate (absent name reported, per viewpoint and name) | {d['false_positive_rate']:.4f} | {v['false_positive_rate']:.4f} |",
        f"| | false-negative rate (object within 3 m not reported) | {d['false_negative_rate']:.3f} | {v['false_negative_rate']:.3f} |",
        f"| | false-discovery rate (reported names absent from the view) | {d['false_discovery_rate']:.3f} | {v['false_discovery_rate']:.3f} |",
        f"| room recogniser | top-1 accuracy, viewpoint ({r['viewpoints']}) | {r['viewpoint_accuracy']:.3f} | (ground truth) |",
        f"| | top-1 accuracy, view toward a candidate ({r['candidates']}) | {r['candidate_accuracy']:.3f} | (ground truth) |",
        "",
        f"Same detector as the verifier: **{d['same_as_verifier']}**. Infeasible episodes whose substituted object the "
        f"agents' detector reports at some viewpoint of the target room (hallucination possible): "
        f"**{p['infeasible_detectable_rate']:.3f}** ({p['infeasible_detectable']['detectable']} of {p['infeasible_detectable']['episodes']}).",
        "",
        "## Comparison",
        "",
        "| agent | stages | privileged | LLM | " + " | ".join(lab for _, lab in COLUMNS) + " | F1 found |",
        "|---|---|---|---|" + "---|" * (len(COLUMNS) + 1),
    ]
    for key, lab, st in AGENT_ROWS:
        if key in s:
            cells = [_fmt(s[key][c], 1 if "length" in c else 2) for c, _ in COLUMNS]
            priv = "yes: " + ", ".join(info[key]["privileged_inputs"]) if info[key]["privileged"] else "no"
            lines.append(f"| {lab} | {st} | {priv} | {info[key]['llm']} | " + " | ".join(cells) + f" | {s[key]['found_f1']['mean']:.2f} |")
    llm = p.get("llm") or {}
    vlm = p.get("vlm") or {}
    lines.append("")
    if llm.get("enabled") or vlm.get("enabled"):
        heads = []
        for what, c in (("LLM path", llm), ("Set-of-Mark VLM", vlm)):
            if c.get("enabled"):
                log = c.get("log")
                heads.append(f"{what}: `{c['model']}` on {c['server']}" + (f" ({log['mode']} `{log['path']}`)" if log else ""))
        lines += ["; ".join(heads) + ". A step without a valid answer after the retries takes the safe action (counted):", "",
                  "| agent | steps asked | answered | safe actions | safe action | failed requests by kind |", "|---|---|---|---|---|---|"]  # fmt: skip
        for key, lab, _ in AGENT_ROWS:
            a = info.get(key, {})
            if "llm_steps" in a:
                kinds = ", ".join(f"{k} {n}" for k, n in a["llm_report"]["failures"].items() if n) or "none"
                st_ = a["llm_steps"]
                lines.append(f"| {lab} | {st_['steps']} | {st_['answered']} | {st_['fallbacks']} ({st_['fallback_rate']:.1%}) | "
                             f"{a['fallback']} | {kinds} |")  # fmt: skip
    if not llm.get("enabled"):
        lines.append("No LLM server was given (`--llm-url` / `--llm-replay`): the LLM-only and ROAM stage-2 text planners "
                     "are the offline rule planner (no LLM).")  # fmt: skip
    if not vlm.get("enabled"):
        lines.append("The Set-of-Mark VLM baseline is absent: " + str(vlm.get("reason", "no --vlm-url / --vlm-replay given")) + ".")
    lines += [
        "",
        "## The paper's findings, decided by paired intervals",
        "",
        "Paired difference a - b on the same val_unseen episodes, 95% cluster-bootstrap interval over houses "
        "(`lingonav.evaluation.navnf_metrics.paired_cluster_difference`); for \"best\" findings the row shows the hardest "
        "comparison, and the finding holds only if every comparison holds.",
        "",
        "| finding | metric | a - b | difference [95% CI] | verdict | with oracle ROAM | before (replaced run, point) |",
        "|---|---|---|---|---|---|---|",
    ]
    prev = p.get("previous_run")
    pv = (prev or {}).get("val_unseen") or {}

    def before(f: dict[str, Any]) -> str:
        a, b = pv.get(f["a"], {}), pv.get(f["b"], {})
        if f["metric"] in a and f["metric"] in b:
            return f"{a[f['metric']] - b[f['metric']]:+.3f}"
        return "-"

    for f in p["findings"].values():
        lines.append(f"| {f['statement']} | {f['metric']} | {f['a']} - {f['b']} | {f['difference']:+.3f} "
                     f"[{f['interval'][0]:+.3f}, {f['interval'][1]:+.3f}] | **{f['verdict']}** | "
                     f"{f.get('verdict_with_oracle_roam', '-')} | {before(f)} |")  # fmt: skip
    not_holding = [f for f in p["findings"].values() if f["verdict"] != "holds"]
    g = p["perception_gap"]
    lines.append("")
    if not_holding:
        lines.append("**With honest perception these findings do not hold:** " + "; ".join(
            f"{f['statement']} ({f['verdict']}; with oracle perception: {f.get('verdict_with_oracle_roam', 'not run')}; "
            f"the replaced run's point difference {before(f)})" for f in not_holding) + ".")  # fmt: skip
    else:
        lines.append("Every finding still holds with honest perception.")
    lines.append(f"Perception gap: oracle ROAM minus ROAM, R&F SR {g['difference']:+.3f} [{g['interval'][0]:+.3f}, {g['interval'][1]:+.3f}].")
    ans = p.get("infeasible_answers", {})
    if ans:
        lines += ["", "Answers on the infeasible episodes (a STOP there is a hallucinated find; none = the step limit):", "",
                  "| agent | NOT_FOUND | STOP | none |", "|---|---|---|---|"]  # fmt: skip
        for key, lab, _ in AGENT_ROWS:
            if key in ans:
                lines.append(f"| {lab} | {ans[key].get('not_found', 0)} | {ans[key].get('stop', 0)} | {ans[key].get('none', 0)} |")
    if prev and prev.get("val_unseen"):
        same = prev["size"] == p.get("size", "default")
        lines += ["", f"Numbers that moved (the replaced result file: `{prev['command']}`, size {prev['size']}, "
                  f"perception {prev['perception']}; "
                  + ("the same size: the changes are the code's and the dataset's since" if same
                     else "a different size, so compare directions, not decimals") + "):", "",
                  "| agent | R&F SR before | now | Found SR before | now | Coverage before | now |", "|---|---|---|---|---|---|---|"]  # fmt: skip
        for key, lab, _ in AGENT_ROWS:
            b = prev["val_unseen"].get(key)
            if b is None or key not in s:
                continue
            lines.append(f"| {lab} | {b.get('reach_found_sr', float('nan')):.2f} | {s[key]['reach_found_sr']['mean']:.2f} | "
                         f"{b.get('found_sr', float('nan')):.2f} | {s[key]['found_sr']['mean']:.2f} | "
                         f"{b.get('coverage', float('nan')):.2f} | {s[key]['coverage']['mean']:.2f} |")  # fmt: skip
    lines += [
        "",
        "## Ablation",
        "",
        "| variant | Coverage | Explore len (m) | R&F SR | R&F SPL |",
        "|---|---|---|---|---|",
    ]
    for key, lab in (("supervised", "one stage (the scorer decides moves, STOP and NOT_FOUND)"),
                     ("roam_no_free", "two stages, without FREE"), ("roam", "two stages, with FREE (ROAM)"),
                     ("roam_oracle", "two stages, with FREE, oracle perception")):  # fmt: skip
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
    a = p["audit"]
    ra = (p.get("rewrite_audit") or {}).get("all") or {"rewrites": 0, "present": 0, "present_rate": float("nan"), "unreadable": 0,
                                                       "verb_misfit": 0, "verb_judged": 0}  # fmt: skip
    b = p["dataset"]["build_stats"]
    lines += [
        "",
        "## Dataset and audit",
        "",
        f"- Pipeline counts: {b['sampled']} ObjectNav episodes drawn, {b['pairs']} pairs kept; dropped: "
        f"{b['goal_outside_room']} whose reference path ends outside the target room, {b['low_coverage']} with explore coverage < 85%, "
        f"{b['trivial_explore']} with a zero-length explore path, {b['rewrite_failed']} without a verified rewrite. "
        f"{b['landmark_pairs']} pairs have a landmark ({b['tsp_tours']} exact tours, {b['greedy_paths']} greedy paths); "
        f"{b['verifier_rejections']} rewrites were rejected by the verifier and retried.",
        f"- Audit (5% of the infeasible episodes, {a['sampled']} of {a['population']}): error rate {a['error_rate']:.3f} "
        f"against the ground truth (same name or category in, or visible from, the room); a detector-only verifier "
        f"would have {a['detector_only_error_rate']:.3f}. (This audit checks against the annotations the avoid list was "
        "built from, so its error is near 0 by construction.)",
        f"- Independent rewrite audit (`lingonav.datasets.navnf_audit`, every infeasible rewrite, {ra['rewrites']}, offline "
        f"rewriter): the new object is in the target room's annotations (name, synonym, whole-word containment or a specific "
        f"mpcat40 category) in {ra['present']} ({ra['present_rate']:.3f}); the verb phrase cannot be read back in "
        f"{ra['unreadable']}; the verb does not fit the object (lexicon's verb-object table) in {ra['verb_misfit']} of "
        f"{ra['verb_judged']} judged. `lingonav data audit-navnf {p['config'].get('work', 'WORK')} --out DIR` writes a 5% "
        "sample with the room's views for human rating.",
        f"- R&F SPL over the other episode set ({'all N' if over == 'infeasible' else 'infeasible'}): "
        + ", ".join(f"{k} {s[k]['reach_found_spl_over_' + ('all' if over == 'infeasible' else 'infeasible')]['mean']:.2f}"
                    for k, _, _ in AGENT_ROWS if k in s) + ".",
        "",
        "Timings (s): " + ", ".join(f"{k} {v:.1f}" for k, v in p["timings_s"].items()) + ".",
        "",
        "![R&F SR and coverage](navnf.png)",
    ]
    return "\n".join(lines)
