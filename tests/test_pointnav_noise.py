"""PointNav noise: actuation mixtures in GridSim, Redwood depth, gaussian RGB, presets, seeding."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lingonav.errors import OptionError
from lingonav.sim.grid_sim import (
    LOCOBOT_FIGURES,
    ActuationNoise,
    GaussianMixture,
    GridAction,
    GridSim,
    GridSimConfig,
    fit_gaussian_mixture,
    locobot_actuation_noise,
)
from lingonav.tasks.batch import VisualConfig
from lingonav.tasks.noise import (
    NOISE_PRESETS,
    gaussian_rgb_noise,
    redwood_depth_moments,
    redwood_depth_noise,
    resolve_noise,
)
from lingonav.tasks.pointnav import (
    PointNavBatch,
    PointNavConfig,
    sample_pointnav_episodes,
)
from lingonav.world.house import generate_house
from lingonav.world.scene import FREE, WALL, Scene

# The 3-sigma truncation shrinks a normal's variance by this factor.
TRUNC3_VAR = 1.0 - 6.0 * math.exp(-4.5) / math.sqrt(2 * math.pi) / (math.erf(3 / math.sqrt(2)))

MIX = GaussianMixture(
    weights=(0.7, 0.3),
    means=((0.02, -0.01, 0.005), (-0.05, 0.03, -0.02)),
    stds=((0.01, 0.02, 0.01), (0.04, 0.01, 0.03)),
)


def open_scene() -> Scene:
    """A 20 m x 20 m empty room (walls at the border): no collisions near the centre."""
    n = 400
    occ = np.full((n, n), FREE, dtype=np.uint8)
    occ[:2, :] = occ[-2:, :] = occ[:, :2] = occ[:, -2:] = WALL
    return Scene("open", "house", 0.05, (0.0, 0.0), occ, np.zeros((n, n), dtype=np.int16))


def test_mixture_samples_have_the_documented_moments():
    u = np.random.default_rng(0).random((200_000, 4))
    x = MIX.sample(u)
    mean, var = MIX.moments()
    assert np.all(np.abs(x.mean(0) - mean) <= 4 * np.sqrt(var / len(x)))
    np.testing.assert_allclose(x.var(0), var, rtol=0.02)
    # truncation: nothing beyond 3 sigma of any component
    m, sd = np.asarray(MIX.means), np.asarray(MIX.stds)
    assert np.all(x >= (m - 3 * sd).min(0) - 1e-12) and np.all(x <= (m + 3 * sd).max(0) + 1e-12)
    np.testing.assert_array_equal(MIX.sample(u[:100]), MIX.sample(u[:100]))  # a function of the uniforms
    # a floor truncates below
    lo = np.full((len(u), 3), -np.inf)
    lo[:, 0] = 0.0
    assert MIX.sample(u, lo)[:, 0].min() >= 0.0


def test_locobot_model_is_habitats_figures():
    m = locobot_actuation_noise("Proportional", 0.5)
    figs = LOCOBOT_FIGURES["Proportional"]["linear"]
    mean, var = m.forward.moments()
    want_mean = 0.5 * np.array([*figs["translation"][0], *figs["rotation"][0]])
    want_var = 0.25 * np.array([*figs["translation"][1], *figs["rotation"][1]]) * TRUNC3_VAR
    np.testing.assert_allclose(mean, want_mean, rtol=1e-9)
    np.testing.assert_allclose(var, want_var, rtol=1e-9)
    assert m.floor_fraction == pytest.approx(0.475)
    with pytest.raises(OptionError, match="controller"):
        locobot_actuation_noise("PID")


def test_em_recovers_a_known_mixture():
    u = np.random.default_rng(1).random((20_000, 4))
    x = MIX.sample(u)
    fit = fit_gaussian_mixture(x, 2, seed=0)
    assert fit.weights[0] == pytest.approx(0.7, abs=0.02)
    np.testing.assert_allclose(fit.means[0], MIX.means[0], atol=0.003)
    np.testing.assert_allclose(fit.means[1], MIX.means[1], atol=0.006)
    # a truncated gaussian is a bit narrower than its parameter
    np.testing.assert_allclose(fit.stds[0], np.asarray(MIX.stds[0]) * math.sqrt(TRUNC3_VAR), rtol=0.06)


def _sim_moves(noise: ActuationNoise, action: int, n: int = 4000, seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    sim = GridSim(open_scene(), n, GridSimConfig(forward_step=0.25, turn_angle_deg=30.0, actuation_noise=noise, seed=seed))
    start = np.tile([[10.0, 10.0]], (n, 1))
    sim.reset(start, np.zeros(n))  # facing north: forward = +y, right = +x
    sim.step(np.full(n, action))
    d = sim.positions - start
    dh = (sim.headings + math.pi) % (2 * math.pi) - math.pi
    return d, dh


def test_gridsim_forward_noise_moments():
    noise = locobot_actuation_noise("Proportional", 0.5)
    d, dh = _sim_moves(noise, int(GridAction.FORWARD))
    mean, var = noise.forward.moments()
    err = np.stack([d[:, 1] - 0.25, d[:, 0], -dh], axis=1)  # along, lateral (right), rotation (left +)
    se = np.sqrt(var / len(err))
    assert np.all(np.abs(err.mean(0) - mean) <= 4 * se), (err.mean(0), mean)
    np.testing.assert_allclose(err.var(0), var, rtol=0.08)


@pytest.mark.parametrize("action, sign", [(int(GridAction.TURN_RIGHT), 1.0), (int(GridAction.TURN_LEFT), -1.0)])
def test_gridsim_turn_noise_overshoots_both_ways(action, sign):
    noise = locobot_actuation_noise("Proportional", 0.5)
    d, dh = _sim_moves(noise, action)
    mean, var = noise.turn.moments()
    over = sign * dh - math.radians(30.0)
    assert over.mean() == pytest.approx(mean[2], abs=4 * math.sqrt(var[2] / len(over)))
    assert over.var() == pytest.approx(var[2], rel=0.08)
    assert d[:, 0].mean() == pytest.approx(mean[1], abs=4 * math.sqrt(var[1] / len(d)))  # lateral is to the right


def test_gridsim_noise_is_seeded_per_agent_and_episode():
    noise = locobot_actuation_noise("ILQR", 1.0)
    cfg = GridSimConfig(actuation_noise=noise, seed=5)
    actions = np.random.default_rng(0).integers(1, 4, 40)

    def run(width: int, slot: int, seed: int, other: int = 1) -> np.ndarray:
        sim = GridSim(open_scene(), width, cfg)
        sim.reset(np.tile([[10.0, 10.0]], (width, 1)), np.zeros(width))
        sim.reseed_noise(np.array([slot]), np.array([seed]))
        for a in actions:
            act = np.full(width, other)
            act[slot] = a
            sim.step(act)
        return np.array([*sim.positions[slot], sim.headings[slot]])

    alone = run(1, 0, 42)
    np.testing.assert_array_equal(alone, run(3, 2, 42))  # slot and neighbours do not matter
    np.testing.assert_array_equal(alone, run(3, 1, 42, other=3))
    assert np.abs(alone - run(1, 0, 43)).max() > 1e-3


def test_actuation_noise_excludes_the_simple_noise():
    with pytest.raises(OptionError, match="actuation_noise"):
        GridSimConfig(actuation_noise=locobot_actuation_noise(), forward_noise_std=0.1).validate()
    with pytest.raises(OptionError, match="weights"):
        GaussianMixture((0.5,), ((0, 0, 0),), ((1, 1, 1),)).validate()


@pytest.mark.parametrize("depth", [1.0, 2.5, 6.0])
def test_redwood_depth_has_the_documented_moments(depth):
    rng = np.random.default_rng(0)
    img = np.full((200, 200), depth, dtype=np.float32)
    x = redwood_depth_noise(img, rng).ravel()
    mean, std = redwood_depth_moments(depth)
    assert x.mean() == pytest.approx(mean, abs=4 * std / math.sqrt(x.size) + 1e-6)
    assert x.std() == pytest.approx(std, rel=0.05)
    # the error grows with depth (disparity noise): about d^2 / 35.13 disparity units
    assert std > 0 and (depth < 2 or std > 0.01)


def test_redwood_depth_drops_far_returns_and_is_seeded():
    img = np.full((8, 8), 3.0, dtype=np.float32)
    img[:, 4:] = 12.0  # beyond the 10 m range
    a = redwood_depth_noise(img, np.random.default_rng(1), 0.0)
    assert np.all(a[:, 4:] == 0) and np.all(a[:, :4] > 0)
    assert np.allclose(a[:, :4], 35.130 * 8 / np.round(35.130 / 3.0 * 8))  # quantised disparity
    b1 = redwood_depth_noise(img, np.random.default_rng(7))
    b2 = redwood_depth_noise(img, np.random.default_rng(7))
    np.testing.assert_array_equal(b1, b2)


def test_gaussian_rgb_noise_moments():
    img = np.full((100, 100, 3), 128, dtype=np.uint8)
    x = gaussian_rgb_noise(img, np.random.default_rng(0), 0.1).astype(float)
    assert x.mean() == pytest.approx(128.0, abs=4 * 25.5 / math.sqrt(x.size))
    assert x.std() == pytest.approx(math.sqrt(25.5**2 + 1 / 12), rel=0.02)
    assert gaussian_rgb_noise(np.full((4, 4, 3), 255, np.uint8), np.random.default_rng(0), 0.1).max() == 255


def test_presets_and_overrides():
    assert NOISE_PRESETS["clean"].actuation_model() is None
    s = resolve_noise("noisy", depth_multiplier=0.0)
    assert s.actuation == "locobot-proportional" and s.actuation_multiplier == 0.5 and s.rgb_intensity == 0.1
    assert s.depth_multiplier == 0.0
    with pytest.raises(OptionError, match="noise"):
        PointNavConfig(noise="loud")
    with pytest.raises(OptionError, match="actuation_noise"):
        PointNavConfig(actuation_noise="roomba")
    with pytest.raises(OptionError, match="goal_sensor"):
        PointNavConfig(goal_sensor="gps")
    assert PointNavConfig(noise="noisy").sim_config(0).actuation_noise is not None


def test_gym_make_takes_the_noise_keywords():
    gym = pytest.importorskip("gymnasium")
    import lingonav.envs  # noqa: F401

    env = gym.make("lingonav/PointNav-v0", noise="noisy", goal_sensor="start_only", sensors=("depth",), resolution=16)
    cfg = env.unwrapped.batch.config
    assert cfg.noise == "noisy" and cfg.goal_sensor == "start_only"
    obs, _ = env.reset(seed=0)
    first = obs["pointgoal"].copy()
    for _ in range(3):
        obs, *_ = env.step(int(GridAction.FORWARD))
    np.testing.assert_array_equal(obs["pointgoal"], first)  # start-only: the same reading all episode
    env.close()


def _noisy_run(width: int, slot: int, ep, other, scene) -> tuple[np.ndarray, np.ndarray]:
    vis = VisualConfig(sensors=("rgb", "depth"), width=16, height=16)
    batch = PointNavBatch({scene.id: scene}, width, config=PointNavConfig(noise="noisy"), visual=vis, seed=9)
    for s in range(width):
        batch.load(s, ep if s == slot else other)
    depths = []
    for a in [1, 1, 3, 1, 2, 1]:
        act = np.full(width, 2)
        act[slot] = a
        batch.step(act)
        depths.append(batch.observe()["depth"][slot])
    return np.stack(depths), batch.pose(slot)[0]


def test_episode_noise_does_not_depend_on_slot_or_batch():
    scene = generate_house(5, rooms=4)
    eps = sample_pointnav_episodes(scene, 2, seed=0)
    d1, p1 = _noisy_run(1, 0, eps[0], eps[1], scene)
    d2, p2 = _noisy_run(3, 2, eps[0], eps[1], scene)
    np.testing.assert_array_equal(d1, d2)
    np.testing.assert_array_equal(p1, p2)
    clean = PointNavBatch({scene.id: scene}, 1, visual=VisualConfig(sensors=("depth",), width=16, height=16))
    clean.load(0, eps[0])
    for a in [1, 1, 3, 1, 2, 1]:
        clean.step(np.array([a]))
    assert np.abs(clean.pose(0)[0] - p1).max() > 1e-3  # the noise moved the agent
