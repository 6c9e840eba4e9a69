"""PPO resumed under torchrun: every rank saves and resumes its own random streams
(``training_state.rank<r>.pt`` beside rank 0's checkpoint), and what cannot be resumed is refused."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch

from lingonav.agents.pointnav_models import ActorCriticConfig, PolicyInputConfig
from lingonav.errors import OptionError
from lingonav.tasks.pointnav import sample_pointnav_episodes
from lingonav.training.distributed import DistContext
from lingonav.training.ppo import PPOConfig, train_ppo
from lingonav.training.resume import rank_state_path, save_rank_state
from lingonav.world.house import generate_house


def _config() -> PPOConfig:
    return PPOConfig(policy=ActorCriticConfig(inputs=PolicyInputConfig(sensors=()), embed=16, hidden=16), total_steps=4 * 8 * 4,
                     num_envs=4, rollout_steps=8, minibatches=2, update_epochs=1, max_episode_steps=10, checkpoint_every=2,
                     device="cpu")  # fmt: skip


def test_what_a_rank_cannot_resume_is_refused(tmp_path) -> None:
    scene = generate_house(7, rooms=4)
    scenes, eps = {scene.id: scene}, sample_pointnav_episodes(scene, 8, seed=1)
    cfg = PPOConfig(**{**_config().__dict__, "total_steps": 4 * 8 * 2})
    train_ppo(eps, scenes, cfg, tmp_path)  # one process: no rank files
    assert not rank_state_path(tmp_path, 0).exists()
    two = DistContext(rank=1, world_size=2)
    with pytest.raises(OptionError, match="made by 1 process"):
        train_ppo(eps, scenes, cfg, tmp_path, dist_ctx=two, resume=True)
    ck = torch.load(tmp_path / "checkpoint.pt", weights_only=False)
    assert ck["training"]["update"] == 2 and ck["training"]["world_size"] == 1
    ck["training"]["world_size"] = 2  # as rank 0 of a two-process run writes it
    torch.save(ck, tmp_path / "checkpoint.pt")
    with pytest.raises(OptionError, match=r"no .*training_state\.rank1\.pt"):
        train_ppo(eps, scenes, cfg, tmp_path, dist_ctx=two, resume=True)
    save_rank_state(tmp_path, 1, 2, update=1, np_rng=np.random.default_rng(0))  # a crash between the ranks' writes
    with pytest.raises(OptionError, match="of update 1 and the checkpoint of update 2"):
        train_ppo(eps, scenes, cfg, tmp_path, dist_ctx=two, resume=True)
    with pytest.raises(OptionError, match="no output directory"):
        train_ppo(eps, scenes, cfg, None, dist_ctx=two, resume=True)


LAUNCHER = textwrap.dedent(
    """
    import json, sys
    from dataclasses import asdict
    from pathlib import Path

    from lingonav.tasks.pointnav import PointNavBatch, sample_pointnav_episodes
    from lingonav.training import distributed as D
    from lingonav.training.ppo import PPOConfig, train_ppo
    from lingonav.world.house import generate_house
    from test_ppo_distributed import _config

    out, mode = Path(sys.argv[1]), sys.argv[2]
    ctx = D.init_from_env(device="cpu")
    scene = generate_house(7, rooms=4)
    eps = sample_pointnav_episodes(scene, 8, seed=1)
    loads = []
    real_load = PointNavBatch.load

    def load(self, slot, episode):
        loads.append(float(episode.geodesic_distance))
        return real_load(self, slot, episode)

    PointNavBatch.load = load

    class Stop(Exception):
        pass

    def log(row):
        if mode == "interrupt" and row.update == 3:
            raise Stop

    record = {"loads": None, "history": None, "fingerprint": None}
    try:
        res = train_ppo(eps, {scene.id: scene}, _config(), out, log=log, dist_ctx=ctx, resume=mode == "resume")
        record = {"loads": loads[:4], "history": [asdict(r) for r in res.history],
                  "fingerprint": D.params_fingerprint(res.model).tolist()}
    except Stop:
        pass
    (out / f"{mode}.rank{ctx.rank}.json").write_text(json.dumps(record))
    D.shutdown(ctx)
    """
)


@pytest.mark.slow  # three two-process torchrun launches: ~75 s on 2 loaded cores
def test_ppo_resumes_under_torchrun_each_rank_its_own_streams(tmp_path) -> None:
    script = tmp_path / "launch_ppo.py"
    script.write_text(LAUNCHER)
    runs = {"full": tmp_path / "full", "interrupt": tmp_path / "part", "resume": tmp_path / "part"}

    def launch(mode: str) -> list[dict]:
        out = runs[mode]
        out.mkdir(exist_ok=True)
        cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2", str(script), str(out), mode]
        here = str(Path(__file__).parent)  # the launcher imports _config from this module
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (here, os.environ.get("PYTHONPATH", "")) if p)}
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env, check=False)
        assert proc.returncode == 0, proc.stderr[-3000:]
        return [json.loads((out / f"{mode}.rank{r}.json").read_text()) for r in (0, 1)]

    full = launch("full")
    launch("interrupt")
    part = runs["interrupt"]
    ck = torch.load(part / "checkpoint.pt", weights_only=False)
    assert ck["training"]["update"] == 2 and ck["training"]["world_size"] == 2
    saved = [torch.load(rank_state_path(part, r), weights_only=False) for r in (0, 1)]
    assert [s["update"] for s in saved] == [2, 2]
    assert saved[0]["rng"]["numpy"] != saved[1]["rng"]["numpy"]  # each rank draws its own episodes
    assert saved[0]["rng"]["numpy"] == ck["training"]["rng"]["numpy"]  # rank 0's file and the checkpoint agree

    resumed = launch("resume")
    for r in (0, 1):
        hist = resumed[r]["history"]
        assert [h["update"] for h in hist] == [1, 2, 3, 4]
        assert [h["env_steps"] for h in hist] == [h["env_steps"] for h in full[r]["history"]]
        assert [h["learning_rate"] for h in hist] == [h["learning_rate"] for h in full[r]["history"]]
        # The first episodes after the restart come from this rank's own saved stream.
        g = np.random.default_rng()
        g.bit_generator.state = saved[r]["rng"]["numpy"]
        geodesic = sorted(_geodesics())
        assert resumed[r]["loads"] == [geodesic[int(g.integers(len(geodesic)))] for _ in range(4)]
    assert resumed[0]["loads"] != resumed[1]["loads"]
    np.testing.assert_array_equal(resumed[0]["fingerprint"], resumed[1]["fingerprint"])  # the replicas stay equal


def _geodesics() -> list[float]:
    scene = generate_house(7, rooms=4)
    return [float(e.geodesic_distance) for e in sample_pointnav_episodes(scene, 8, seed=1)]
