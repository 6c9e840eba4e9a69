"""Trained checkpoints in the Gymnasium envs (issue 22, item 4): ``make_for_checkpoint`` builds the
env with the settings the checkpoint was trained with, and ``CheckpointPolicy`` plays an episode
in it with the actions (and metrics) the evaluation runner gets on the same episode; an env with
other settings is an OptionError naming them."""

from __future__ import annotations

from dataclasses import asdict

import gymnasium as gym
import pytest
from gymnasium.utils.env_checker import check_env

torch = pytest.importorskip("torch")

import lingonav.envs  # noqa: E402
from lingonav.agents.baselines import make_agent  # noqa: E402
from lingonav.agents.checkpoint import checkpoint_dict, read_checkpoint, save_checkpoint_file  # noqa: E402
from lingonav.envs import CheckpointPolicy, checkpoint_env_kwargs, make_for_checkpoint  # noqa: E402
from lingonav.errors import OptionError  # noqa: E402
from lingonav.evaluation.runner import evaluate  # noqa: E402


def _same_as_runner(path, env, episodes, scenes) -> list:
    """Play each episode in ``env`` with the checkpoint's policy, and through the runner with the
    agent ``lingonav evaluate --agent PATH`` builds (two episodes per batch): the same actions
    and metrics."""
    policy = CheckpointPolicy(path, env=env)
    runs = [policy.run_episode(env, options={"episode_id": e.episode_id}) for e in episodes]
    res = evaluate(make_agent(str(path)), read_checkpoint(path)["task"], episodes, scenes, batch_size=2)
    assert [r.episode_id for r in runs] == [r["episode_id"] for r in res.results] == [e.episode_id for e in episodes]
    for run, rec in zip(runs, res.results):
        assert run.task_actions == rec["actions"], rec["episode_id"]
        assert run.metrics == rec["metrics"], rec["episode_id"]
        assert len(run.actions) == rec["metrics"]["steps"]
    # The comparison can fail: the untrained agents do not take one action throughout.
    assert len({a for r in runs for a in r.task_actions}) >= 2
    return runs


# --- street ---------------------------------------------------------------------------------
STREET = {"houses": 1, "episodes_per_house": 4, "seed": 0}
PARTS = ("route", "goal")  # not the default parts: the env must be given the checkpoint's


@pytest.fixture(scope="module")
def street(tmp_path_factory):
    """An untrained tiny seq2seq street agent (random weights, seeded) saved as a checkpoint,
    with the vocabulary of the env's routes read with ``PARTS``."""
    from lingonav.agents.seq2seq_street import Seq2SeqConfig, Seq2SeqStreetAgent, Vocab
    from lingonav.envs.street_env import street_world
    from lingonav.tasks.street import ViewConfig
    from lingonav.training.street_trainer import StreetTrainConfig, TrainedStreetAgent

    regions, routes = street_world("gridport", STREET["seed"], "train", STREET["houses"], STREET["episodes_per_house"], "google")
    vocab = Vocab.build([e.text(PARTS) for e in routes])
    views = ViewConfig()
    torch.manual_seed(1)
    model = Seq2SeqStreetAgent(Seq2SeqConfig(vocab_size=len(vocab), direction_dim=views.cnn_dim + views.ocr_dim + 4, word_dim=8,
                                             hidden=8, action_dim=8, visual_dim=8))  # fmt: skip
    trained = TrainedStreetAgent(model=model.eval(), vocab=vocab, config=StreetTrainConfig(parts=PARTS), log=[], views=views)
    path = trained.save(tmp_path_factory.mktemp("street") / "s2s.pt")
    return {"path": path, "regions": {r.id: r for r in regions}}


def test_street_checkpoint_in_the_env_acts_as_in_the_runner(street) -> None:
    env_id, kwargs = checkpoint_env_kwargs(street["path"])
    assert env_id == "lingonav/Street-v0" and kwargs["instruction_text"] is True and kwargs["config"].parts == PARTS
    env = make_for_checkpoint(street["path"], **STREET)
    inner = env.unwrapped
    assert inner.batch.config.parts == PARTS and isinstance(env.observation_space["instruction_text"], gym.spaces.Text)
    check_env(inner)
    obs, info = env.reset(options={"episode_id": inner.episodes[1].episode_id})
    assert info["episode_id"] == inner.episodes[1].episode_id
    assert obs["instruction_text"] == inner.episodes[1].text(PARTS)  # the text the agent tokenises
    runs = _same_as_runner(street["path"], env, inner.episodes, street["regions"])
    for run in runs:  # the env's actions: STOP 0, candidate k -> k + 1
        assert run.actions == [a + 1 for a in run.task_actions]
        assert run.terminated == (run.task_actions[-1] == -1)


def test_street_checkpoint_refuses_an_env_with_other_settings(street) -> None:
    plain = gym.make("lingonav/Street-v0", **STREET)  # default parts, no instruction text
    with pytest.raises(OptionError, match=r"parts: checkpoint \['route', 'goal'\], env \['orientation', 'route', 'goal'\]") as e:
        CheckpointPolicy(street["path"], env=plain)
    assert "instruction_text" in str(e.value) and str(street["path"]) in str(e.value)
    with pytest.raises(OptionError, match="parts"):
        make_for_checkpoint(street["path"], parts=("goal",), **STREET)
    # Named in allow_changes, the difference is accepted (the user's choice, on record).
    env = make_for_checkpoint(street["path"], parts=("goal",), allow_changes=("parts",), **STREET)
    assert env.unwrapped.batch.config.parts == ("goal",)
    CheckpointPolicy(street["path"], env=env, allow_changes=("parts",))


# --- RoomNav --------------------------------------------------------------------------------
ROOMNAV = {"houses": 1, "episodes_per_house": 3, "rooms": (4, 5), "seed": 0}


@pytest.fixture(scope="module")
def roomnav(tmp_path_factory):
    """An untrained tiny RoomNav navigator and encoder (seeded, its actor sharpened) saved with a
    30-degree turn, 25-step task and a depth panorama (what the env must be built with)."""
    from lingonav.agents.roomnav_models import RoomNavModelConfig, RoomNavNavigator
    from lingonav.agents.visual_encoder import FrozenVisualEncoder, PanoramaFeaturizer, RoomObjectCNN, VisualEncoderConfig
    from lingonav.tasks.roomnav import RoomNavConfig
    from lingonav.training.roomnav_trainer import save_roomnav_checkpoint

    torch.manual_seed(0)
    enc = VisualEncoderConfig(channels=(8, 8), feature_dim=16)
    featurizer = PanoramaFeaturizer(FrozenVisualEncoder(RoomObjectCNN(enc)), enc, depth_bins=4)
    model = RoomNavNavigator(RoomNavModelConfig(modules=("su_pn",), feature_dim=featurizer.dim, hidden=16, visual_dim=16))
    with torch.no_grad():  # a sharp actor, so that the untrained navigator's actions follow what it sees
        model.actor.weight.mul_(30.0)
        model.actor.bias.zero_()
    task = RoomNavConfig(max_steps=25, turn_angle_deg=30.0)
    return {"path": save_roomnav_checkpoint(tmp_path_factory.mktemp("roomnav") / "rn.pt", model, featurizer, task_config=task)}


def test_roomnav_checkpoint_in_the_env_acts_as_in_the_runner(roomnav) -> None:
    env = make_for_checkpoint(roomnav["path"], **ROOMNAV)
    inner = env.unwrapped
    cfg = inner.batch.config
    assert cfg.turn_angle_deg == 30.0 and cfg.max_steps == 25 and cfg.panorama.depth is True
    assert env.spec.max_episode_steps == 25 and inner.visual.sensors == ()  # only what the agent reads
    space = env.observation_space
    assert set(space) == {"target_room", "panorama_rgb", "panorama_depth"} and space["panorama_rgb"].shape == (3, 32, 32, 3)
    check_env(inner)
    _same_as_runner(roomnav["path"], env, inner.episodes, inner.scenes)
    # The same settings as keywords, in the checkpoint's stored (JSON) form.
    again = gym.make("lingonav/RoomNav-v0", sensors=(), **ROOMNAV, **read_checkpoint(roomnav["path"])["task_config"])
    assert again.unwrapped.batch.config == cfg
    CheckpointPolicy(roomnav["path"], env=again)


def test_roomnav_checkpoint_refuses_an_env_with_other_settings(roomnav) -> None:
    plain = gym.make("lingonav/RoomNav-v0", **ROOMNAV)
    with pytest.raises(OptionError, match=r"max_steps: checkpoint 25, env 500.*panorama: checkpoint .*turn_angle_deg: "
                                          r"checkpoint 30\.0, env 10\.0"):  # fmt: skip
        CheckpointPolicy(roomnav["path"], env=plain)
    with pytest.raises(OptionError, match=r"panorama\.depth: checkpoint True, env False"):
        make_for_checkpoint(roomnav["path"], panorama={"depth": False}, **ROOMNAV)
    with pytest.raises(OptionError, match="config"):
        make_for_checkpoint(roomnav["path"], config={}, **ROOMNAV)
    # A longer step limit, accepted by name; gym.make's TimeLimit follows it.
    env = make_for_checkpoint(roomnav["path"], max_steps=40, allow_changes=("max_steps",), **ROOMNAV)
    assert env.unwrapped.max_steps == 40 and env.spec.max_episode_steps == 40


# --- PointNav -------------------------------------------------------------------------------
POINTNAV = {"houses": 1, "episodes_per_house": 2, "rooms": (4, 5)}


def test_pointnav_bc_checkpoint_in_the_env_acts_as_in_the_runner(tmp_path) -> None:
    from lingonav.agents.pointnav_models import BCPolicy, BCPolicyConfig, PolicyInputConfig
    from lingonav.training.bc import save_checkpoint

    torch.manual_seed(0)
    path = tmp_path / "bc.pt"
    policy = BCPolicy(BCPolicyConfig(inputs=PolicyInputConfig(sensors=("depth",), resolution=16)))
    with torch.no_grad():  # sharp weights choosing among the moves: the untrained policy's actions follow what it sees
        for weight in (p for p in policy.parameters() if p.dim() > 1):
            weight.mul_(10.0)
        policy.head.bias.copy_(torch.tensor([-50.0, 0.0, 0.0, 0.0, -50.0, -50.0]))  # STOP and the looks: never
    save_checkpoint(path, policy)
    # A checkpoint may record only some task fields: this one was trained on 40-step episodes.
    save_checkpoint_file(path, {**read_checkpoint(path), "task_config": {"max_steps": 40}})
    env = make_for_checkpoint(path, seed=0, **POINTNAV)
    inner = env.unwrapped
    assert inner.visual.sensors == ("depth",) and inner.visual.width == 16 and inner.max_steps == 40
    _same_as_runner(path, env, inner.episodes, inner.scenes)
    with pytest.raises(OptionError, match="sensors: checkpoint reads depth, env lacks depth"):
        CheckpointPolicy(path, env=gym.make("lingonav/PointNav-v0", sensors=("rgb",), resolution=16, **POINTNAV))
    with pytest.raises(OptionError, match="resolution: checkpoint 16x16, env 32x32"):
        CheckpointPolicy(path, env=gym.make("lingonav/PointNav-v0", sensors=("depth",), resolution=32, **POINTNAV))
    with pytest.raises(OptionError, match="task: checkpoint 'pointnav', env 'roomnav'"):
        CheckpointPolicy(path, env=gym.make("lingonav/RoomNav-v0", sensors=("depth",), resolution=16, **POINTNAV))


def test_pointnav_ppo_checkpoint_in_the_env_acts_as_in_the_runner(tmp_path) -> None:
    from lingonav.agents.pointnav_models import ActorCriticConfig, PolicyInputConfig, RecurrentActorCritic

    torch.manual_seed(0)
    cfg = ActorCriticConfig(inputs=PolicyInputConfig(sensors=("depth",), resolution=16), embed=16, hidden=16)
    model = RecurrentActorCritic(cfg)
    path = save_checkpoint_file(tmp_path / "ppo.pt", checkpoint_dict(
        kind="ppo", task="pointnav", config=asdict(cfg), state_dict=model.state_dict(), visual=cfg.inputs.visual_spec(),
        task_config={"max_steps": 30}))  # fmt: skip
    env = make_for_checkpoint(path, seed=0, **POINTNAV)
    _same_as_runner(path, env, env.unwrapped.episodes, env.unwrapped.scenes)


# --- NAV-NF ---------------------------------------------------------------------------------
NAVNF = {"houses": 2, "episodes_per_house": 8, "seed": 0}


@pytest.fixture(scope="module")
def navnf(tmp_path_factory):
    """A candidate scorer behaviour-cloned for two epochs on the env's episodes, saved as a
    ``navnf_supervised`` and a ``navnf_roam`` checkpoint trained with the task's default sensors.

    The default room recogniser takes 10-20 s to train on its 10 houses, so for this module both
    the env and the runner get a small one trained on the env's house in its place (the same
    object on both sides, as two parts of one process share the trained default)."""
    from lingonav.tasks import navnf_sensors
    from lingonav.training.navnf_trainer import NavNFTrainConfig, collect_demonstrations, save_scorer_checkpoint, train_scorer

    inner = gym.make("lingonav/NavNF-v0", **NAVNF).unwrapped
    scenes = inner.scenes
    recognizer = navnf_sensors.RoomRecognizer.train(list(scenes.values()), navnf_sensors.RoomRecognizerConfig(epochs=3, hidden=16))
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(navnf_sensors, "default_room_recognizer", lambda *args, **kwargs: recognizer)
        demos = collect_demonstrations(inner.episodes, scenes, stage="full")
        model, _log = train_scorer(demos, NavNFTrainConfig(epochs=2, batch_size=32))
        folder = tmp_path_factory.mktemp("navnf")
        paths = {kind: save_scorer_checkpoint(folder / f"{kind}.pt", model, kind) for kind in ("supervised", "roam")}
        yield {"paths": paths, "scenes": scenes, "recognizer": recognizer, "model": model, "folder": folder}


@pytest.mark.parametrize("kind", ["supervised", "roam"])
def test_navnf_checkpoint_in_the_env_acts_as_in_the_runner(navnf, kind) -> None:
    from lingonav.envs.navnf_env import TASK_SENSOR_KEYS
    from lingonav.tasks.navnf_sensors import NavNFSensorConfig

    path = navnf["paths"][kind]
    env_id, kwargs = checkpoint_env_kwargs(path)
    assert env_id == "lingonav/NavNF-v0" and kwargs == {"task_sensors": NavNFSensorConfig()}  # as recorded: the defaults
    env = make_for_checkpoint(path, **NAVNF)
    inner = env.unwrapped
    assert set(env.observation_space) == {"instruction", "candidate_heading", "candidate_distance", "candidate_mask",
                                          *TASK_SENSOR_KEYS}  # fmt: skip
    check_env(inner)
    episodes = inner.episodes[:4]  # two pairs: a feasible episode and its infeasible twin each
    runs = _same_as_runner(path, env, episodes, navnf["scenes"])
    answers = {-1: 0, -2: 1}  # the env's STOP and NOT_FOUND
    for run in runs:
        assert run.actions == [answers.get(a, a + 2) for a in run.task_actions]
        assert run.terminated == (run.task_actions[-1] in answers)  # (an answer on the last step is both)
    if kind == "supervised":  # it answers both ways on these episodes (ROAM walks until truncated here)
        assert {r.task_actions[-1] for r in runs} >= set(answers)


def test_navnf_env_shows_the_agent_what_the_task_batch_shows(navnf) -> None:
    """Step by step, the policy's reading of the env's observation (labels decoded, the
    instruction as text) is the task batch's observation of the same episode, the one
    ``lingonav evaluate`` gives the agent: every key it reads, detections included."""
    import numpy as np

    from lingonav.tasks.navnf import NavNFTaskBatch

    path = navnf["paths"]["supervised"]
    env = make_for_checkpoint(path, **NAVNF)
    policy = CheckpointPolicy(path, env=env)
    batch = NavNFTaskBatch(navnf["scenes"], 1)  # the default sensors, as the runner builds them
    keys = ("active", "instruction", "viewpoint", "candidate_node", "candidate_heading", "candidate_distance", "candidate_mask",
            "candidate_free", "room_probs", "room_type", "candidate_room_probs", "candidate_room_type", "detection_name",
            "detection_score", "detection_depth", "detection_heading", "detection_mask")  # fmt: skip
    steps = detections = 0
    for ep in env.unwrapped.episodes[::4]:
        obs, _ = env.reset(options={"episode_id": ep.episode_id})
        batch.load(0, ep)
        policy.reset(ep.episode_id)
        done = False
        while not done:
            mine, theirs = policy.batch_observations(obs), batch.observe()
            k = theirs["candidate_mask"].shape[1]  # the batch's width; the env's K is wider, its extra columns padding
            assert not mine["candidate_mask"][:, k:].any()
            for key in keys:
                got = mine[key][:, :k] if key.startswith("candidate_") else mine[key]
                np.testing.assert_array_equal(got, theirs[key], err_msg=key)
                assert got.dtype == theirs[key].dtype or got.dtype.kind == theirs[key].dtype.kind, key
            steps += 1
            detections += int(theirs["detection_mask"].sum())
            a = policy.act_task(obs)
            obs, _r, terminated, truncated, _info = env.step(policy.to_env_action(a))
            batch.step(np.array([a]))
            done = terminated or truncated
    assert steps > 40 and detections > steps  # many steps, and detections at most of them


def test_navnf_checkpoint_refuses_an_env_without_its_sensors(navnf) -> None:
    from lingonav.tasks.navnf_sensors import AgentDetectorConfig, NavNFSensorConfig

    path = navnf["paths"]["roam"]
    with pytest.raises(OptionError, match=r"task_sensors: the checkpoint's agent reads the task's sensors"):
        CheckpointPolicy(path, env=gym.make("lingonav/NavNF-v0", **NAVNF))
    other = NavNFSensorConfig(detector=AgentDetectorConfig(seed=5))
    with pytest.raises(OptionError, match=r"task_sensors\.detector\.seed: checkpoint 0, env 5"):
        make_for_checkpoint(path, task_sensors=other, **NAVNF)
    env = make_for_checkpoint(path, task_sensors=other, allow_changes=("task_sensors.detector.seed",), **NAVNF)
    CheckpointPolicy(path, env=env, allow_changes=("task_sensors.detector",))
    with pytest.raises(OptionError, match="lacks the task's sensors"):
        CheckpointPolicy(path).act(gym.make("lingonav/NavNF-v0", **NAVNF).reset(seed=0)[0])


def test_navnf_checkpoint_with_its_own_recogniser_needs_it_passed(navnf) -> None:
    """A checkpoint trained with a recogniser of named houses records their names, not the
    recogniser: the env is refused until it is given that recogniser."""
    from lingonav.tasks.navnf_sensors import NavNFSensorConfig
    from lingonav.training.navnf_trainer import save_scorer_checkpoint

    sensors = NavNFSensorConfig(recognizer=navnf["recognizer"])
    path = save_scorer_checkpoint(navnf["folder"] / "own.pt", navnf["model"], "roam", sensors=sensors)
    with pytest.raises(OptionError, match=r"task_sensors\.recognizer.*trained on \['house_000000'\].*NavNFSensorConfig\(recognizer="):
        make_for_checkpoint(path, **NAVNF)
    with pytest.raises(OptionError, match=r"task_sensors\.recognizer: checkpoint \{.*'trained_on': \['house_000000'\]\}, env 'default_room_recognizer'"):
        make_for_checkpoint(path, task_sensors=True, **NAVNF)
    env = make_for_checkpoint(path, task_sensors=sensors, **NAVNF)
    assert env.unwrapped.batch.sensors.recognizer is navnf["recognizer"]
    run = CheckpointPolicy(path, env=env).run_episode(env, options={"episode_id": env.unwrapped.episodes[2].episode_id})
    assert run.episode_id == env.unwrapped.episodes[2].episode_id and run.metrics["steps"] == len(run.actions)


def test_every_checkpoint_kind_has_an_env() -> None:
    from lingonav.agents.checkpoint import AGENT_KINDS

    assert set(lingonav.envs.checkpoints.ENV_KINDS) == set(AGENT_KINDS)
    assert lingonav.envs.checkpoints.NAVNF_KINDS == ("navnf_supervised", "navnf_roam")
