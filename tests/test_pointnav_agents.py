"""PointNav agents: the estimated-pose classical agent (observations only), the oracle-pose one,
one action set for the env, BC and PPO, and the benchmark's pieces."""

from __future__ import annotations

import argparse
import inspect
import math

import numpy as np
import pytest

from lingonav.agents.classical import (
    ClassicalAgent,
    EstimatedPoseClassicalAgent,
    band_scan,
    wall_orientation,
)
from lingonav.tasks.batch import VisualConfig
from lingonav.tasks.loop import describe_agent, is_privileged, run_episodes
from lingonav.tasks.pointnav import (
    PointNavBatch,
    PointNavConfig,
    sample_pointnav_episodes,
)
from lingonav.tasks.registry import get_task
from lingonav.world.house import generate_house


def _episode_frame_pose(batch: PointNavBatch, slot: int) -> np.ndarray:
    """The true pose of ``slot`` in its episode frame (start at the origin, facing +y)."""
    xy, h, _ = PointNavBatch.pose(batch, slot)
    sx, sy, sh = batch.start_poses[slot]
    dx, dy = xy[0] - sx, xy[1] - sy
    c, s = math.cos(sh), math.sin(sh)
    return np.array([dx * c - dy * s, dx * s + dy * c, (h - sh) % (2 * math.pi)])


def test_estimated_pose_agent_declares_nothing_privileged():
    assert EstimatedPoseClassicalAgent.privileged == ()
    assert "pose" not in EstimatedPoseClassicalAgent.privileged
    assert list(inspect.signature(EstimatedPoseClassicalAgent.act).parameters) == ["self", "observations"]
    assert not is_privileged(EstimatedPoseClassicalAgent())
    oracle = describe_agent(ClassicalAgent())
    assert oracle["privileged"] and oracle["privileged_inputs"] == ["pose"] and oracle["name"] == "classical (oracle pose)"
    assert describe_agent(EstimatedPoseClassicalAgent())["name"] == "classical (estimated pose)"


@pytest.mark.parametrize("noise", ["clean", "noisy"])
def test_estimated_pose_stays_bounded_and_never_reads_the_pose(noise):
    scene = generate_house(103, rooms=(4, 6))
    cfg = PointNavConfig(noise=noise, max_geodesic=6.0)
    ep = sample_pointnav_episodes(scene, 1, seed=4, config=cfg)[0]
    vis = VisualConfig(sensors=("depth",), width=96, height=96)
    batch = PointNavBatch({scene.id: scene}, 1, config=cfg, visual=vis, seed=1)

    def no_pose(*_a, **_k):
        raise AssertionError("the estimated-pose agent read batch.pose")

    batch.pose = no_pose  # type: ignore[method-assign]  # the loop and the agent must never call it
    agent = EstimatedPoseClassicalAgent()
    errors: list[float] = []
    act = agent.act

    def act_and_track(observations):  # the harness, not the agent, looks at the truth
        actions = act(observations)
        truth = _episode_frame_pose(batch, 0)  # the pose the agent acted from
        errors.append(float(np.hypot(*(truth[:2] - np.asarray(agent.pose_estimate(0))[:2]))))
        return actions

    agent.act = act_and_track  # type: ignore[method-assign]
    (_, _, result), = list(run_episodes(batch, agent, [ep]))
    assert errors and max(errors) < 0.3, max(errors)
    assert result["metrics"]["steps"] < 120
    if noise == "clean":
        assert result["metrics"]["success"] == 1.0


def test_pointgoal_at_the_start_is_enough():
    """Both classical agents read the goal once, so a start-only goal sensor changes nothing."""
    scene = generate_house(104, rooms=(4, 5))
    eps = sample_pointnav_episodes(scene, 2, seed=3, config=PointNavConfig(max_geodesic=6.0))
    vis = VisualConfig(sensors=("depth",), width=48, height=48)
    runs = []
    for sensor in ("gps_compass", "start_only"):
        batch = PointNavBatch({scene.id: scene}, 2, config=PointNavConfig(goal_sensor=sensor), visual=vis)
        runs.append([r["actions"] for _, _, r in run_episodes(batch, ClassicalAgent(), eps)])
    assert runs[0] == runs[1]


def test_wall_orientation_and_band_scan():
    # a straight wall 2 m ahead, seen square on: walls at 0 (mod 90) in the agent frame
    depth = np.full((32, 32), 2.0, dtype=np.float32)
    f, r = band_scan(depth, 90.0, 6.0, 0.1, 0.25, push=0.0)
    np.testing.assert_allclose(f, 2.0)
    psi, strength = wall_orientation(f, r)
    assert strength > 0.99 and abs(psi) < 1e-6
    # the same wall seen after turning 20 degrees: the wall appears rotated by 20 degrees
    a = math.radians(20)
    cols = (2 * (np.arange(32) + 0.5) / 32 - 1)  # tan of each column's ray angle
    # z-depth of a plane at distance 2 whose normal is 20 degrees to the left of forward
    z = 2.0 / (np.cos(a) + cols * np.sin(a))
    f2, r2 = band_scan(np.tile(z, (32, 1)).astype(np.float32), 90.0, 6.0, 0.1, 0.25, push=0.0)
    psi2, _ = wall_orientation(f2, r2)
    assert abs(abs(math.degrees(psi2)) - 20.0) < 0.5


def test_one_action_set_for_env_bc_and_ppo():
    pytest.importorskip("torch")
    gym = pytest.importorskip("gymnasium")
    import lingonav.envs  # noqa: F401
    from lingonav.agents.pointnav_models import (
        NUM_POINTNAV_ACTIONS,
        ActorCriticConfig,
        BCPolicy,
        BCPolicyConfig,
        PolicyInputConfig,
        RecurrentActorCritic,
    )

    env = gym.make("lingonav/PointNav-v0", sensors=("depth",), resolution=16)
    n = len(get_task("pointnav").actions)
    assert n == 6 and "LOOK_UP" in get_task("pointnav").actions and "LOOK_DOWN" in get_task("pointnav").actions
    assert env.action_space.n == n == NUM_POINTNAV_ACTIONS
    assert ActorCriticConfig().num_actions == BCPolicyConfig().num_actions == n
    inputs = PolicyInputConfig(sensors=(), resolution=16)
    assert RecurrentActorCritic(ActorCriticConfig(inputs=inputs)).actor.out_features == n
    assert BCPolicy(BCPolicyConfig(inputs=PolicyInputConfig(resolution=16))).head.out_features == n
    # the restricted set stays available
    assert RecurrentActorCritic(ActorCriticConfig(inputs=inputs, num_actions=4)).actor.out_features == 4
    env.close()


def test_ppo_acts_in_the_full_action_set(tmp_path):
    pytest.importorskip("torch")
    from lingonav.agents.pointnav_models import ActorCriticConfig, PolicyInputConfig
    from lingonav.training.ppo import PPOAgent, PPOConfig, train_ppo

    scene = generate_house(7, rooms=4)
    eps = sample_pointnav_episodes(scene, 4, seed=1)
    cfg = PPOConfig(policy=ActorCriticConfig(inputs=PolicyInputConfig(sensors=())), total_steps=256, num_envs=4,
                    rollout_steps=64, minibatches=2, update_epochs=1)  # fmt: skip
    res = train_ppo(eps, {scene.id: scene}, cfg, None)
    agent = PPOAgent(res.model, seed=0)
    batch = PointNavBatch({scene.id: scene}, 4)
    seen: set[int] = set()

    def note(step):
        seen.update(int(a) for a in step.actions)

    list(run_episodes(batch, agent, eps, on_step=note))
    assert seen <= set(range(6)) and seen & {4, 5}, seen  # LOOK_UP / LOOK_DOWN are sampled too


# --- the benchmark's pieces -------------------------------------------------------------
def _records(values: dict[str, list[float]], metric: str = "spl") -> list[dict]:
    return [
        {"episode_id": f"{h}_{k}", "scene_id": h, "metrics": {metric: v}}
        for h, vs in values.items() for k, v in enumerate(vs)
    ]


def test_bench_findings_verdicts():
    from lingonav.bench.pointnav import MIN_DECIDING_HOUSES, _finding, _stage_seconds

    n = MIN_DECIDING_HOUSES
    a = _records({f"h{i}": [0.9, 0.8, 0.9 - 0.01 * i] for i in range(n)})
    b = _records({f"h{i}": [0.2, 0.1, 0.3 - 0.01 * i] for i in range(n)})
    assert _finding("x", "a beats b", a, b, "spl", 0)["verdict"] == "holds"
    assert _finding("x", "b beats a", b, a, "spl", 0)["verdict"] == "reversed"
    mixed = _records({f"h{i}": [0.9, 0.1, 0.5] if i % 2 else [0.1, 0.9, 0.5] for i in range(n)})
    assert _finding("x", "?", mixed, _records({f"h{i}": [0.5] * 3 for i in range(n)}), "spl", 0)["verdict"] == "undecided"
    # The same clear difference on three houses: the interval is reported, the finding is not decided.
    few = _finding("x", "a beats b", a[:9], b[:9], "spl", 0)
    assert few["houses"] == 3 and few["difference"]["lo"] > 0
    assert few["verdict"] == "undecided" and few["interval_side"] == "holds" and "3 houses" in few["reason"]
    one_house = _finding("x", "?", _records({"h1": [1.0]}), _records({"h1": [0.0]}), "spl", 0)
    assert one_house["verdict"] == "undecided" and "two houses" in one_house["reason"]
    # Stage seconds: a reused stage keeps its own time, BC's comes from its log, a resumed PPO's is estimated.
    st = _stage_seconds({"eval": 5.0, "train_bc": 0.1, "train_ppo": 0.2, "total": 5.3}, {"train_bc": 40.0},
                        {"history": [{"env_steps": 1000}], "final_fps": 10.0}, ["train_bc", "train_ppo"])
    assert st["stages"] == {"eval": 5.0, "train_bc": 40.0, "train_ppo": 100.0} and st["total"] == 145.0
    assert st["estimated"] == ["train_ppo"]


def test_bench_size_preset_fills_only_defaults():
    from lingonav.bench.pointnav import (
        SIZES,
        _apply_size,
        _command,
        _int_list,
        configure,
    )

    p = argparse.ArgumentParser()
    configure(p)
    args = p.parse_args(["--size", "small", "--houses", "12"])
    small = _apply_size(args)
    assert small.houses == 12  # given on the command line: kept
    assert small.episodes == SIZES["small"]["episodes"] and small.data_sizes == SIZES["small"]["data_sizes"]
    assert _command(small) == "lingonav bench pointnav --size small --houses 12"
    assert _int_list("300, 100,1000") == [100, 300, 1000]
    with pytest.raises(ValueError, match="data-sizes"):
        _int_list("0,10")
    assert p.parse_args([]).data_sizes == "100,300,1000,3000" and p.parse_args([]).noise_settings == "clean,noisy"


@pytest.mark.slow  # ~70 s: every stage of the benchmark at a toy size
def test_bench_tiny_path(tmp_path):
    import json

    from lingonav.bench.pointnav import configure, run_bench

    p = argparse.ArgumentParser()
    configure(p)
    args = p.parse_args([
        "--out", str(tmp_path / "w"), "--results", str(tmp_path / "r"), "--houses", "3", "--episodes", "4",
        "--test-houses", "2", "--test-episodes", "1", "--resolution", "16", "--classical-resolution", "32", "--bc-epochs", "1",
        "--dagger-iterations", "1", "--dagger-episodes", "2", "--dagger-epochs", "1", "--ppo-steps", "1024",
        "--data-sizes", "2,4", "--data-size-min-updates", "1", "--eval-batch", "2", "--rgb-resolution", "16",
        "--rgb-pretrain-views", "16", "--rgb-pretrain-steps", "1", "--explore-steps", "20", "--explore-episodes", "2",
        "--ans-collect-steps", "10", "--ans-heldout-steps", "6", "--ans-mapper-epochs", "1", "--ans-pose-epochs", "1",
        "--ans-ppo-updates", "1", "--jobs", "1",
    ])
    run_bench(args)
    doc = json.loads((tmp_path / "r" / "pointnav.json").read_text())
    assert doc["size"] == "default" and set(doc["results"]) == {"clean", "noisy"}
    for setting in ("clean", "noisy"):
        rows = doc["results"][setting]
        assert rows["classical_oracle_pose"]["privileged"] is True
        assert rows["classical_estimated_pose"]["privileged"] is False
        assert rows["active_neural_slam"]["privileged"] is False and rows["frontier"]["privileged"] is False
    assert set(doc["exploration"]["table"]) == {"active_neural_slam", "active_neural_slam_random_goals", "frontier", "random"}
    assert [r["demonstrations"] for r in doc["data_size"]["rows"]] == [2, 4]
    assert doc["noise"]["noisy"]["actuation"] == "locobot-proportional"
    assert 0 <= doc["bc_rgb_frozen"]["teacher_forcing_step_accuracy_val_unseen"] <= 1
    assert "bc_rgb_frozen" in doc["results"]["clean"]
    assert {f["verdict"] for f in doc["findings"]} <= {"holds", "reversed", "undecided"}
    assert "classical (oracle pose) [privileged]" in (tmp_path / "r" / "pointnav.md").read_text()
    assert doc["resumed_stages"] == [] and set(doc["training_seconds_from_logs"]) == {"train_bc", "train_dagger", "train_ppo"}

    # --resume in the same --out: every finished stage is read back, the numbers are the same
    args.resume = True
    run_bench(args)
    again = json.loads((tmp_path / "r" / "pointnav.json").read_text())
    assert {"train_bc_rgb_frozen", "train_active_neural_slam", "exploration", "data_size",
            "eval_clean_bc", "eval_noisy_frontier", "train_bc", "train_ppo"} <= set(again["resumed_stages"])  # fmt: skip
    assert again["training_seconds_from_logs"]["train_bc"] == doc["training_seconds_from_logs"]["train_bc"]
    assert "train_ppo" not in again["training_seconds_from_logs"]
    assert again["results"] == doc["results"] and again["findings"] == doc["findings"]
    assert again["exploration"] == doc["exploration"]
    assert [h["success"] for h in again["ppo"]["history"]] == [h["success"] for h in doc["ppo"]["history"]]

    # --jobs 2 in a fresh folder: the stages spread over two processes, the same numbers
    args.resume = False
    args.jobs = 2
    args.out, args.results = str(tmp_path / "w2"), str(tmp_path / "r2")
    run_bench(args)
    two = json.loads((tmp_path / "r2" / "pointnav.json").read_text())
    assert two["jobs"] == 2 and two["results"] == doc["results"] and two["findings"] == doc["findings"]
    untimed = lambda ex: {k: {kk: vv for kk, vv in row.items() if kk != "seconds"} for k, row in ex["table"].items()}  # noqa: E731
    assert untimed(two["exploration"]) == untimed(doc["exploration"]) and two["exploration"]["records"] == doc["exploration"]["records"]
    assert [r["success"] for r in two["data_size"]["rows"]] == [r["success"] for r in doc["data_size"]["rows"]]
    assert (tmp_path / "w2" / "worker1.log").exists()
    claims = list((tmp_path / "w2" / "stages").glob(".*.claim"))
    assert claims and all(_nobody_holds(c) for c in claims)  # every claim given back


def test_bench_stage_cache_reuses_only_the_same_options(tmp_path):
    from lingonav.bench.pointnav import _StageCache, configure

    p = argparse.ArgumentParser()
    configure(p)
    args = p.parse_args(["--out", str(tmp_path)])
    _StageCache(tmp_path, args, resume=False).put("eval_clean_bc", {"success": 1.0}, 12.5)
    assert _StageCache(tmp_path, args, resume=False).get("eval_clean_bc") is None  # without --resume: run it
    cache = _StageCache(tmp_path, args, resume=True)
    assert cache.get("eval_clean_bc") == ({"success": 1.0}, 12.5) and cache.reused == ["eval_clean_bc"]
    assert cache.get("exploration") is None  # never finished
    other = p.parse_args(["--out", str(tmp_path), "--explore-steps", "400"])
    assert _StageCache(tmp_path, other, resume=True).get("eval_clean_bc") is None  # other options: run again
    moved = p.parse_args(["--out", str(tmp_path / "elsewhere"), "--results", "x", "--resume"])
    assert _StageCache(tmp_path, moved, resume=True).get("eval_clean_bc") is not None  # where results go is no option


def _nobody_holds(path) -> bool:
    from lingonav.outdir import try_lock, unlock

    fd = try_lock(path)
    if fd is not None:
        unlock(fd)
    return fd is not None


def _hold_lock_in_a_child(path):
    """A child process that holds a flock on ``path`` until killed (started once it holds it)."""
    import subprocess
    import sys

    code = ("import fcntl, os, sys, time; fd = os.open(sys.argv[1], os.O_RDWR | os.O_CREAT); "
            "fcntl.flock(fd, fcntl.LOCK_EX); print('held', flush=True); time.sleep(60)")  # fmt: skip
    proc = subprocess.Popen([sys.executable, "-c", code, str(path)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "held"
    return proc


def test_bench_stages_side_by_side_take_only_unclaimed_ones(tmp_path):
    """--jobs: a stage another live process has claimed is left to it and read back once written;
    a claim whose process is gone (killed) is taken over; the test-set options leave training stages' keys alone."""
    import threading

    from lingonav.bench.pointnav import _run_stages, _StageCache, configure

    p = argparse.ArgumentParser()
    configure(p)
    args = p.parse_args(["--out", str(tmp_path), "--jobs", "2", "--run-token", "t1"])
    mine, other = _StageCache(tmp_path, args, resume=False), _StageCache(tmp_path, args, resume=False)
    (tmp_path / "stages").mkdir()
    other_proc = _hold_lock_in_a_child(tmp_path / "stages" / ".eval_clean_bc.claim")  # the other process has it
    try:
        computed: list[str] = []

        def cached(name, compute, hit=None):  # run_bench's, with the cache above
            hit = hit if hit is not None else mine.get(name)
            if hit is not None:
                return hit[0]
            computed.append(name)
            value = compute()
            mine.put(name, value, 1.0)
            return value

        def the_other_finishes():
            while "exploration" not in computed:
                time.sleep(0.01)
            other.put("eval_clean_bc", "from the other process", 3.0)

        import time

        t = threading.Thread(target=the_other_finishes)
        t.start()
        out = _run_stages({"eval_clean_bc": lambda: "computed here", "exploration": lambda: "mine"}, cached, mine, True, poll_s=0.01)
        t.join()
        assert out == {"eval_clean_bc": "from the other process", "exploration": "mine"} and computed == ["exploration"]
    finally:
        other_proc.kill()
        other_proc.wait()
    gone = _hold_lock_in_a_child(tmp_path / "stages" / ".data_size.claim")
    assert not mine.claim("data_size")
    gone.kill()  # (SIGKILL: no clean-up of its own)
    gone.wait()
    assert mine.claim("data_size") and mine.claim("data_size") and not other.claim("data_size")
    mine.release("data_size")
    assert other.claim("data_size")
    other.release("data_size")
    # another run (no --resume) does not read this run's stages; the test set is no training option
    later = _StageCache(tmp_path, p.parse_args(["--out", str(tmp_path)]), resume=False)
    assert later.get("exploration") is None
    mine.put("train_active_neural_slam", "ans", 5.0)
    moved = p.parse_args(["--out", str(tmp_path), "--test-houses", "20", "--max-test", "7", "--resume"])
    resumed = _StageCache(tmp_path, moved, resume=True)
    assert resumed.get("train_active_neural_slam") == ("ans", 5.0) == resumed.get("train_active_neural_slam")
    assert resumed.reused == ["train_active_neural_slam"]  # looked up twice, reused once
    assert _StageCache(tmp_path, moved, resume=True).get("exploration") is None


def test_bench_test_set_is_apart_from_the_dataset():
    from lingonav.bench.pointnav import _test_set, configure
    from lingonav.datasets.generate import DatasetSpec, house_id, house_seed

    p = argparse.ArgumentParser()
    configure(p)
    args = p.parse_args(["--test-houses", "3", "--test-episodes", "2"])
    spec = DatasetSpec(tasks=("pointnav",), houses=30, episodes=4, seed=0, rooms=(5, 9))
    eps, scenes = _test_set(args, spec)
    dataset_ids = {house_id(house_seed(spec, i)) for i in range(spec.houses)}
    assert len(scenes) == 3 and not set(scenes) & dataset_ids
    assert len(eps) == 6 and {e.scene_id for e in eps} == set(scenes) and all(e.split == "test" for e in eps)
    again, _ = _test_set(args, spec)
    assert [e.to_dict() for e in again] == [e.to_dict() for e in eps]  # same seed, same test set
