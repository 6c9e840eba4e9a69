"""DAgger's per-step action mixture (Ross, Gordon and Bagnell 2011), shared by the PointNav and
RoomNav trainers' rollouts (``run_episodes(..., choose=...)``)."""

from __future__ import annotations

import numpy as np


def dagger_mix(expert: np.ndarray, proposed: np.ndarray, beta: float, rng: np.random.Generator) -> np.ndarray:
    """The executed actions of one DAgger step: per slot the expert's action with probability
    ``beta``, else the learner's ``proposed`` one.

    ``a_i = expert_i if u_i < beta else proposed_i`` with ``u = rng.random(n)``, one draw per slot
    and step (so ``beta = 1`` is pure imitation and ``beta = 0`` the learner alone; Ross et al.
    2011, "A Reduction of Imitation Learning and Structured Prediction to No-Regret Online
    Learning", Algorithm 3.1's mixture policy ``beta_i pi* + (1 - beta_i) pi_i`` drawn per step).
    """
    expert = np.asarray(expert)
    use_expert = rng.random(len(expert)) < beta
    return np.where(use_expert, expert, np.asarray(proposed))
