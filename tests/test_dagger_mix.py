"""DAgger's per-step mixture, the one both trainers use."""

from __future__ import annotations

import numpy as np

from lingonav.training.dagger import dagger_mix


def test_dagger_mix_draws_once_per_slot_and_keeps_the_rule():
    expert, learner = np.arange(1000), -np.arange(1000) - 1
    assert np.array_equal(dagger_mix(expert, learner, 1.0, np.random.default_rng(0)), expert)
    assert np.array_equal(dagger_mix(expert, learner, 0.0, np.random.default_rng(0)), learner)
    u = np.random.default_rng(3).random(1000)
    out = dagger_mix(expert, learner, 0.3, np.random.default_rng(3))
    assert np.array_equal(out, np.where(u < 0.3, expert, learner))
    assert abs(np.mean(out == expert) - 0.3) < 0.05


def test_both_trainers_mix_with_it():
    import inspect

    from lingonav.training import demos, roomnav_trainer

    assert "dagger_mix(" in inspect.getsource(demos.rollout_trajectories)
    assert "dagger_mix(" in inspect.getsource(roomnav_trainer.MixtureController.choose)
