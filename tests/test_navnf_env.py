"""``lingonav/NavNF-v0``'s ``task_sensors`` option: off by default (the spaces SB3 is fed stay as
they were); on, the observation holds the NAV-NF task's own sensors -- the agents' detector and
the room recogniser with their error models, never the verifier's detector or ground truth."""

from __future__ import annotations

import json
from dataclasses import asdict

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("torch")

import lingonav.envs  # noqa: E402,F401
from lingonav.envs.navnf_env import (  # noqa: E402
    TASK_SENSOR_KEYS,
    detection_names,
    task_sensor_config,
    task_sensor_settings,
)
from lingonav.errors import OptionError  # noqa: E402
from lingonav.tasks.navnf_sensors import (  # noqa: E402
    AgentDetector,
    AgentDetectorConfig,
    CandidateViewConfig,
    NavNFSensorConfig,
    RoomRecognizer,
    RoomRecognizerConfig,
    node_room_types,
    verifier_detections,
)

WORLD = {"houses": 2, "episodes_per_house": 8, "seed": 0}
PLAIN_KEYS = {"instruction", "candidate_heading", "candidate_distance", "candidate_mask"}


@pytest.fixture(scope="module")
def sensors():
    """The task's sensors with a small room recogniser trained on the env's house (the default
    one takes 10-20 s to train)."""
    scenes = gym.make("lingonav/NavNF-v0", **WORLD).unwrapped.scenes
    rec = RoomRecognizer.train(list(scenes.values()), RoomRecognizerConfig(epochs=3, hidden=16))
    return NavNFSensorConfig(recognizer=rec)


def test_task_sensors_are_off_by_default_and_add_only_their_keys(sensors) -> None:
    plain = gym.make("lingonav/NavNF-v0", **WORLD)
    assert set(plain.observation_space) == PLAIN_KEYS and plain.unwrapped.task_sensors is None
    assert gym.make("lingonav/NavNF-v0", task_sensors=False, **WORLD).observation_space == plain.observation_space
    env = gym.make("lingonav/NavNF-v0", task_sensors=sensors, **WORLD)
    space = env.observation_space
    assert list(space) == [*plain.observation_space, *TASK_SENSOR_KEYS]  # the plain keys first, unchanged
    assert all(space[k] == plain.observation_space[k] for k in PLAIN_KEYS) and env.action_space == plain.action_space
    k, d = env.unwrapped.k, sensors.detector.max_detections
    assert space["detection_name"].shape == (d,) and space["candidate_room_probs"].shape == (k, 29)
    assert space["viewpoint"].n == max(len(s.navgraph) for s in env.unwrapped.scenes.values())
    names = env.unwrapped.detection_names
    assert names == detection_names() and names[0] == "" and space["detection_name"].high.max() == len(names) - 1


def test_task_sensor_observations_are_the_agents_detector_and_recogniser(sensors) -> None:
    env = gym.make("lingonav/NavNF-v0", task_sensors=sensors, **WORLD)
    inner = env.unwrapped
    names = np.asarray(inner.detection_names, dtype=object)
    detector = AgentDetector(sensors.detector, sensors.camera, sensors.free)
    rng = np.random.default_rng(0)
    differs_from_verifier = not_one_hot = detected = 0
    for ep in inner.episodes[:3]:
        obs, _info = env.reset(options={"episode_id": ep.episode_id})
        scene = inner.scenes[ep.scene_id]
        node_probs, _edge_probs = sensors.recognizer.probabilities(scene)
        for _ in range(8):
            assert env.observation_space.contains(obs)
            assert obs["instruction_text"] == ep.instruction
            here = int(obs["viewpoint"])
            mask = obs["detection_mask"].astype(bool)
            det = detector.detect(scene, here, ep.episode_id)  # the agents' detector, seeded by episode and viewpoint
            assert list(names[obs["detection_name"][mask]]) == list(det.names) and not obs["detection_name"][~mask].any()
            np.testing.assert_allclose(obs["detection_score"][mask], det.scores, rtol=1e-6)
            np.testing.assert_allclose(obs["room_probs"], node_probs[here], rtol=1e-6)
            assert obs["room_type"] == int(np.argmax(node_probs[here]))
            detected += int(mask.sum())
            differs_from_verifier += set(det.names) != set(verifier_detections(scene, here, sensors.camera).names)
            truth = node_room_types(scene)[here]
            not_one_hot += bool(obs["room_probs"][truth] < 0.999)
            cmask = obs["candidate_mask"].astype(bool)
            assert (obs["candidate_node"][~cmask] == -1).all() and (obs["candidate_room_type"][~cmask] == -1).all()
            moves = np.flatnonzero(cmask)
            obs, _r, terminated, truncated, _info = env.step(int(rng.choice(moves)) + 2)
            if terminated or truncated:
                break
    assert detected > 0 and differs_from_verifier > 0 and not_one_hot > 0


def test_vector_env_observes_the_task_sensors_as_the_single_env(sensors) -> None:
    vec = gym.make_vec("lingonav/NavNF-v0", num_envs=2, task_sensors=sensors, **WORLD)
    single = gym.make("lingonav/NavNF-v0", task_sensors=sensors, **WORLD)
    assert vec.single_observation_space == single.observation_space
    obs, _ = vec.reset(seed=3)
    one, _ = single.reset(seed=3)  # sub-env 0 reset with seed 3 plays what the single env reset with 3 plays
    assert vec.observation_space.contains(obs)
    for key in TASK_SENSOR_KEYS:
        np.testing.assert_array_equal(np.asarray(obs[key][0]), np.asarray(one[key]), err_msg=key)
    for _ in range(3):
        obs, *_ = vec.step(np.array([2, 0]))  # sub-env 1 STOPs: its next step autoresets
        assert vec.observation_space.contains(obs)


def test_task_sensor_config_forms_and_refusals(sensors) -> None:
    from lingonav.training.navnf_trainer import sensor_settings

    assert task_sensor_config(False) is None and task_sensor_config(None) is None
    assert task_sensor_config(True) == NavNFSensorConfig()
    # The plain form is the one NAV-NF checkpoints record (meta["sensors"]); as JSON, too.
    for cfg in (NavNFSensorConfig(), NavNFSensorConfig(detector=AgentDetectorConfig(seed=4, threshold=0.8))):
        assert task_sensor_settings(cfg) == sensor_settings(cfg)
        again = task_sensor_config(json.loads(json.dumps(task_sensor_settings(cfg))))
        assert again == cfg and hash(again.detector) == hash(cfg.detector)
    assert task_sensor_settings(sensors) == sensor_settings(sensors)
    with pytest.raises(OptionError, match=r"task_sensors\.recognizer.*trained on \['house_000000'\]"):
        task_sensor_config(task_sensor_settings(sensors))
    assert task_sensor_config({**task_sensor_settings(NavNFSensorConfig()), "recognizer": sensors.recognizer}) == sensors
    with pytest.raises(OptionError, match="does not observe candidate views"):
        task_sensor_config(NavNFSensorConfig(candidate_views=CandidateViewConfig()))
    with pytest.raises(OptionError, match="candidate_views"):
        gym.make("lingonav/NavNF-v0", task_sensors={"candidate_views": asdict(CandidateViewConfig())}, **WORLD)
    with pytest.raises(TypeError, match="unknown sensor setting"):
        task_sensor_config({"detektor": {}})
    with pytest.raises(TypeError, match="task_sensors must be"):
        gym.make("lingonav/NavNF-v0", task_sensors="yes", **WORLD)
