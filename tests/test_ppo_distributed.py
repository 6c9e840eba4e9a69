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


# --- the ddp entry points: --out on every rank, --resume -------------------------------------
def test_ddp_entry_points_give_every_rank_the_out_dir_and_resume(tmp_path, monkeypatch) -> None:
    import lingonav.datasets.generate as G
    import lingonav.training.demos as DM
    import lingonav.training.ppo as P
    from lingonav.training import ddp

    rank1 = DistContext(rank=1, world_size=2)  # a non-main rank, as torchrun starts it
    monkeypatch.setattr(ddp.D, "init_from_env", lambda **k: rank1)
    calls: list[tuple] = []

    class FakeDataset:
        def __init__(self, path):
            pass

        def episodes(self, task, split):
            return []

        def scenes_for(self, episodes):
            return {}

    monkeypatch.setattr(G, "Dataset", FakeDataset)
    monkeypatch.setattr(P, "train_ppo", lambda eps, scenes, cfg, out, **k: calls.append(("ppo", out, k["resume"], k["dist_ctx"])))
    assert ddp.main(["ppo", "--data", "d", "--out", str(tmp_path), "--resume"]) == 0
    assert calls == [("ppo", str(tmp_path), True, rank1)]  # not None on rank 1: it writes training_state.rank1.pt there

    class Demos:
        def __init__(self) -> None:
            self.trajectories, self.meta = [], {}

    monkeypatch.setattr(DM, "load_demonstrations", lambda path: Demos())
    monkeypatch.setattr(ddp, "train_bc_ddp", lambda trajs, cfg, out, ctx, **k: calls.append(("bc", out, k["resume"], cfg.learning_rate)) or (None, []))
    assert ddp.main(["bc", "--demos", "x", "--out", str(tmp_path), "--lr", "0.25"]) == 0
    assert ddp.main(["bc", "--demos", "x", "--out", str(tmp_path), "--resume", "--learning-rate", "0.5"]) == 0
    assert calls[1:] == [("bc", str(tmp_path), False, 0.25), ("bc", str(tmp_path), True, 0.5)]


@pytest.fixture(scope="module")
def bc_demos(tmp_path_factory):
    from lingonav.training.demos import DemoConfig, collect_demonstrations

    scene = generate_house(9, rooms=4)
    eps = sample_pointnav_episodes(scene, 6, seed=2)
    out = tmp_path_factory.mktemp("demos")
    return collect_demonstrations(eps, {scene.id: scene}, out, DemoConfig(resolution=16, num_slots=3, max_steps=60), show_progress=False)


def _bc_config(epochs: int = 3):
    from lingonav.agents.pointnav_models import BCPolicyConfig
    from lingonav.training.bc import BCConfig

    return BCConfig(policy=BCPolicyConfig(inputs=PolicyInputConfig(resolution=16), embed=16, hidden=16), epochs=epochs,
                    batch_size=2, device="cpu")  # fmt: skip


def test_bc_ddp_resumes_to_the_uninterrupted_weights(bc_demos, tmp_path) -> None:
    from lingonav.training import distributed as D
    from lingonav.training.ddp import train_bc_ddp

    cfg = _bc_config()
    full, full_rows = train_bc_ddp(bc_demos.trajectories, cfg, tmp_path / "full", DistContext())

    class Stop(Exception):
        pass

    def stop(row):
        if row["epoch"] == 0:
            raise Stop

    part = tmp_path / "part"
    with pytest.raises(Stop):
        train_bc_ddp(bc_demos.trajectories, cfg, part, DistContext(), log=stop)
    ck = torch.load(part / "checkpoint.pt", weights_only=False)
    assert ck["training"]["epoch"] == 0 and ck["training"]["phase"] == "bc_ddp" and ck["training"]["world_size"] == 1
    resumed, rows = train_bc_ddp(bc_demos.trajectories, cfg, part, DistContext(), resume=True)
    assert rows == full_rows and [r["epoch"] for r in rows] == [0, 1, 2]
    np.testing.assert_array_equal(D.params_fingerprint(resumed).numpy(), D.params_fingerprint(full).numpy())
    # Not resumable: another config, another number of processes, a rank without the directory.
    with pytest.raises(OptionError, match="another config"):
        train_bc_ddp(bc_demos.trajectories, _bc_config(epochs=4), part, DistContext(), resume=True)
    with pytest.raises(OptionError, match="made by 1 process"):
        train_bc_ddp(bc_demos.trajectories, cfg, part, DistContext(rank=1, world_size=2), resume=True)
    with pytest.raises(OptionError, match="no output directory"):
        train_bc_ddp(bc_demos.trajectories, cfg, None, DistContext(rank=1, world_size=2), resume=True)


BC_LAUNCHER = textwrap.dedent(
    """
    import json, sys
    from pathlib import Path

    from lingonav.training import distributed as D
    from lingonav.training.ddp import train_bc_ddp
    from lingonav.training.demos import load_demonstrations
    from test_ppo_distributed import _bc_config

    demos, out, mode = sys.argv[1], Path(sys.argv[2]), sys.argv[3]
    ctx = D.init_from_env(device="cpu")

    class Stop(Exception):
        pass

    def log(row):
        if mode == "interrupt" and row["epoch"] == 0:
            raise Stop  # on every rank at the same epoch

    record = {"rows": None, "fingerprint": None}
    try:
        policy, rows = train_bc_ddp(load_demonstrations(demos).trajectories, _bc_config(), out, ctx, resume=mode == "resume", log=log)
        record = {"rows": rows, "fingerprint": D.params_fingerprint(policy).tolist()}
    except Stop:
        pass
    (out / f"{mode}.rank{ctx.rank}.json").write_text(json.dumps(record))
    D.shutdown(ctx)
    """
)


@pytest.mark.slow  # three two-process torchrun launches
def test_bc_ddp_resumes_under_torchrun_to_the_uninterrupted_weights(bc_demos, tmp_path) -> None:
    script = tmp_path / "launch_bc.py"
    script.write_text(BC_LAUNCHER)
    runs = {"full": tmp_path / "full", "interrupt": tmp_path / "part", "resume": tmp_path / "part"}

    def launch(mode: str) -> list[dict]:
        out = runs[mode]
        out.mkdir(exist_ok=True)
        cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2", str(script),
               str(bc_demos.path), str(out), mode]  # fmt: skip
        here = str(Path(__file__).parent)
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(p for p in (here, os.environ.get("PYTHONPATH", "")) if p)}
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env, check=False)
        assert proc.returncode == 0, proc.stderr[-3000:]
        return [json.loads((out / f"{mode}.rank{r}.json").read_text()) for r in (0, 1)]

    full = launch("full")
    launch("interrupt")
    part = runs["interrupt"]
    saved = [torch.load(rank_state_path(part, r), weights_only=False) for r in (0, 1)]
    assert [s["update"] for s in saved] == [0, 0] and torch.load(part / "checkpoint.pt", weights_only=False)["training"]["epoch"] == 0
    assert not torch.equal(saved[0]["rng"]["generator"], saved[1]["rng"]["generator"])  # each rank its own batch order
    resumed = launch("resume")
    for r in (0, 1):
        assert resumed[r]["rows"] == full[r]["rows"]
        np.testing.assert_array_equal(resumed[r]["fingerprint"], full[r]["fingerprint"])
    np.testing.assert_array_equal(resumed[0]["fingerprint"], resumed[1]["fingerprint"])
