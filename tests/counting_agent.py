"""An agent wrapper for resumption tests: it notes every episode it is started on."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np


class CountingAgent:
    """``inner``'s actions, with the id of every episode started (``reset``) appended to ``started``."""

    def __init__(self, inner: object, started: list[str]) -> None:
        self.inner = inner
        self.name = inner.name  # type: ignore[attr-defined]
        self.started = started

    def reset(self, mask: np.ndarray, episode_ids: Sequence[str | None]) -> None:
        self.started.extend(str(episode_ids[s]) for s in np.flatnonzero(mask))
        self.inner.reset(mask, episode_ids)  # type: ignore[attr-defined]

    def act(self, observations: Mapping[str, np.ndarray]) -> np.ndarray:
        return self.inner.act(observations)  # type: ignore[attr-defined]
