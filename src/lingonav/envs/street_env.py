"""The street route-following Gymnasium environment ``lingonav/Street-v0``, single (``StreetEnv``) and natively vectorised (``StreetVectorEnv``).

Subclasses of :class:`lingonav.envs.nav_env.NavEnv` / :class:`~lingonav.envs.nav_env.NavVectorEnv`
over :class:`lingonav.tasks.street.StreetTaskBatch`; everything not said here (seeding, the
vector env's next-step autoreset and ``info`` masks, keyword checking, the step-limit
keywords) is as in :mod:`lingonav.envs.nav_env`.

    import gymnasium as gym
    import lingonav.envs  # noqa: F401  (registers the ids)
    env = gym.make("lingonav/Street-v0", city="oakvale", instructions="google")
    env = gym.make("lingonav/Street-v0", instruction_text=True)  # also the instruction as text
    vec = gym.make_vec("lingonav/Street-v0", num_envs=16, seed=0)

## Description

Touchdown / StreetLearn-style route following in a procedural city
(:mod:`lingonav.world.city`): the agent stands on a street-graph node (nodes about 20 m
apart, every intersection a node), reads directions such as "Head east on 6th St toward 4th
Ave. In 90 m, turn right onto 4th Ave. In 170 m, arrive at the destination. Destination will
be on the left, past the grocery." (:mod:`lingonav.language.route_instructions`), sees an
8-view panorama, and either moves to one of the navigable directions or stops. It must stop
less than 40 m from the end of the route.

## Action Space

``Discrete(K + 1)``, ``K = max(max_candidates, largest node degree)`` (8 by default):

| action | meaning |
|---|---|
| 0 | STOP: "I am there" |
| ``k + 1`` | move to candidate ``k`` (the agent then faces the direction it moved in); an index beyond the node's candidates stays put for a step |

## Observation Space

A ``Dict``; ``D = 104`` view features (40 pooled-colour "CNN" values and a 64-bucket hashed
bag of words of the shop signs readable in the view, :func:`lingonav.tasks.street.view_features`):

| key | space | meaning |
|---|---|---|
| ``instruction`` | ``Box(0, V, (200,), int64)`` | token ids, 0-padded (0 pad, 1 unknown, then the episodes' words sorted; ``env.vocab``) |
| ``panorama`` | ``Box(-1, 1, (8, D), float32)`` | the 8 views, view ``k`` facing ``k * 45`` degrees clockwise from the heading |
| ``compass`` | ``Box(0, 2 pi, (1,), float32)`` | the heading, radians clockwise from north (the panoramas are north-aligned) |
| ``candidate_heading`` | ``Box(-pi, pi, (K,), float32)`` | bearing of each candidate from the heading, clockwise positive |
| ``candidate_distance`` | ``Box(0, 200, (K,), float32)`` | metres to each candidate |
| ``candidate_mask`` | ``MultiBinary(K)`` | 1 for the node's real candidates |
| ``candidate_features`` | ``Box(-1, 1, (K, D), float32)`` | the view nearest each candidate's direction |
| ``instruction_text`` | ``Text(N, min_length=0)``, only with ``instruction_text=True`` | the instruction as text (:meth:`StreetEpisode.text <lingonav.tasks.street.StreetEpisode.text>` of ``parts``), what the street agents tokenise with their own vocabulary |

``instruction_text``'s ``N`` is the longest of the env's instructions, at least 2,048
characters, and its character set the printable ASCII characters and any other character in
them. It is off by default (Stable-Baselines3's policies take no ``Text`` space); a trained
street checkpoint's env (:func:`lingonav.envs.make_for_checkpoint`) has it.

Candidates are ordered by relative heading from just clockwise of behind, through straight
ahead, to directly behind (:mod:`lingonav.sim.graph_sim`); padding rows are zeros. No node
ids and no street names: nothing of the graph beyond the current node's ways.

## Rewards

``r_t = (d_{t-1} - d_t) + success_bonus * success_t``: progress in metres along the graph
towards the goal node, plus ``success_bonus`` (2.5) on the step that ends the episode
successfully.

## Starting State

An episode drawn uniformly, with replacement, from the env's routes (sub-env ``i`` of a
vector env from its own generator): the route's start node, facing along one of its streets.
The default routes are generated in memory: ``houses`` (2) regions of the ``split`` of city
``city`` (:data:`lingonav.world.city.CITY_STYLES`; regions 0-6 are ``train``, 7 ``dev``,
8-9 ``test``) and ``episodes_per_house`` (500) routes of 200-1400 m in each, 1,000 routes;
``gym.make`` takes a few seconds the first time in a process (regions and their rendered
views are cached per process).

## Episode End

- **Termination**: STOP (action 0).
- **Truncation**: ``max_steps`` actions (80) without STOP; the registration's
  ``spec.max_episode_steps`` is the same 80. With ``score_truncated`` (the default) a cut-off
  episode is scored where the agent stands, as Touchdown scores the final panorama.

On the last step ``info["metrics"]`` holds the episode's metrics
(:meth:`lingonav.tasks.street.StreetTaskBatch.result`): ``success``, ``oracle_success``,
``spl``, ``error_distance`` (metres), ``ndtw``, Touchdown's ``tc``, ``spd`` (hops) and
``sed``, ``path_length``, ``steps`` (actions) and ``moves``.

## Arguments

    gym.make("lingonav/Street-v0", seed=None, split="train", houses=2, episodes_per_house=500,
             city="gridport", instructions="google", max_candidates=8, render_mode=None,
             config=None, **task_settings)

- ``city``: the city style; ``instructions``: the instruction style, ``"google"`` or
  ``"classic"`` (:data:`lingonav.language.route_instructions.STYLES`).
- ``instruction_text``: also observe the instruction as text (``False``).
- ``houses``, ``episodes_per_house``: the generic scene and episode counts every lingonav env
  takes; here city regions (of ``split``: at most 7 train, 1 dev, 2 test) and routes per region.
- ``seed``, ``render_mode``, ``render_view``, ``max_episode_steps``: as in
  :mod:`lingonav.envs.nav_env` (``render()`` is the top-down map of the region with the
  route, the walk and the agent).
- ``rooms``, ``sensors``, ``resolution`` (house-generator and camera keywords of the house
  tasks) are accepted, so that one call works for every lingonav id, and have no effect: the
  street views are the fixed 8-view features. ``data=DIR`` is not supported (an error).
- ``config``: a :class:`~lingonav.tasks.street.StreetConfig`; ``**task_settings``: any of its
  fields (``success_distance``, ``max_steps``, ``success_bonus``, ``score_truncated``,
  ``parts`` -- the instruction parts given, ``("orientation", "route", "goal")``, ``views`` --
  how the views are encoded, a :class:`~lingonav.tasks.street.ViewConfig` or its dict).
- ``reset(options={"episode_id": id})`` plays that route (as in :mod:`lingonav.envs.nav_env`).

## Version History

Bumped as :mod:`lingonav.envs.nav_env` says.

- v0: initial release. Added since, without a bump (off by default): the ``instruction_text``
  keyword and observation.
"""

from __future__ import annotations

import string
from collections import OrderedDict
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from lingonav.envs.nav_env import (
    InstructionVocab,
    NavEnv,
    NavVectorEnv,
    SlotDraws,
    episode_cap,
    resolve_seed,
    task_config,
)
from lingonav.tasks.registry import TaskSpec, get_task
from lingonav.tasks.street import (
    MAX_CANDIDATES,
    N_VIEWS,
    StreetConfig,
    StreetEpisode,
    StreetTaskBatch,
    sample_routes,
)
from lingonav.world.city import CITY_STYLES, SPLITS, CityRegion, generate_region

ENV_ID = "lingonav/Street-v0"
#: Instruction tokens observed (longer instructions are cut).
MAX_INSTRUCTION_TOKENS = 200
#: Upper bound of ``candidate_distance``, metres.
MAX_STEP_DISTANCE = 200.0
DEFAULT_REGIONS = 2
DEFAULT_ROUTES_PER_REGION = 500
#: The env's own keywords besides :data:`lingonav.envs.nav_env.ENV_ARGUMENTS`.
STREET_ARGUMENTS = ("city", "instructions", "instruction_text")
#: Least ``max_length`` of the ``instruction_text`` space (characters).
MIN_INSTRUCTION_CHARS = 2048
#: Characters the ``instruction_text`` space always allows (printable ASCII, space the only whitespace).
INSTRUCTION_CHARSET = frozenset(string.ascii_letters + string.digits + string.punctuation + " ")

_REGIONS: OrderedDict[tuple[str, int, int], CityRegion] = OrderedDict()
_ROUTES: OrderedDict[tuple[str, int, int, int, str], list[StreetEpisode]] = OrderedDict()
_CACHE = 16


def street_world(
    city: str, seed: int, split: str, regions: int, routes: int, instructions: str
) -> tuple[list[CityRegion], list[StreetEpisode]]:
    """The regions of ``split`` of ``city`` (seed ``seed``) and ``routes`` routes in each,
    cached per process (the same arguments give the same objects)."""
    if city not in CITY_STYLES:
        raise gym.error.Error(f"unknown city {city!r}; choose from {', '.join(CITY_STYLES)}")
    indices = [k for k, s in enumerate(SPLITS) if s == split]
    if not indices:
        raise gym.error.Error(f"unknown split {split!r}; choose from {sorted(set(SPLITS))}")
    if not 1 <= regions <= len(indices):
        raise gym.error.Error(f"houses={regions}: the {split} split of a city has 1..{len(indices)} regions")
    out_regions, out_routes = [], []
    for k in indices[:regions]:
        key = (city, int(seed), k)
        r = _REGIONS.get(key)
        if r is None:
            r = _REGIONS[key] = generate_region(CITY_STYLES[city], int(seed), k)
            while len(_REGIONS) > _CACHE:
                _REGIONS.popitem(last=False)
        rkey = (city, int(seed), k, int(routes), instructions)
        eps = _ROUTES.get(rkey)
        if eps is None:
            eps = _ROUTES[rkey] = sample_routes(r, int(routes), int(seed), style=instructions)
            while len(_ROUTES) > _CACHE:
                _ROUTES.popitem(last=False)
        out_regions.append(r)
        out_routes += eps
    return out_regions, out_routes


class _StreetCore:
    """World, spaces and observation assembly shared by the single and the vector env."""

    _fused_graph_step = False  # the street observation is the batch's own (panoramas, features)

    _city: str = "gridport"
    _instructions_style: str = "google"
    _with_text: bool = False

    @classmethod
    def default_config(cls, spec: TaskSpec) -> Any:
        """The street task's config (``max_steps=80``)."""
        return StreetConfig()

    def _setup(  # type: ignore[override]
        self, task: str, num_slots: int, data: str | None, split: str, seed: int | None, houses: int,
        episodes_per_house: int, rooms: tuple[int, int], sensors: Sequence[str], resolution: int, max_candidates: int,
        options: dict[str, Any] | None = None, max_episode_steps: int | None = None,
    ) -> None:
        self.task = task
        spec = get_task(task)
        where = f"lingonav env {task!r}"
        config = task_config(spec, dict(options or {}), where=where)
        config = episode_cap(config, self.default_config(spec).max_steps, max_episode_steps, where=where)
        if data is not None:
            raise gym.error.Error(f"{ENV_ID} generates its city regions; data= is not supported (got {data!r})")
        world_seed, self.draw_seed = resolve_seed(seed)
        regions, self.episodes = street_world(self._city, world_seed, split, houses, episodes_per_house, self._instructions_style)
        self.scenes = {r.id: r.scene for r in regions}  # what the top-down frames draw
        self.batch = StreetTaskBatch({r.id: r for r in regions}, num_slots, config=config, max_candidates=max_candidates)
        self.draws = SlotDraws([self.draw_seed + i for i in range(num_slots)], len(self.episodes))
        self._graph = True  # the graph-task step and frames of NavEnv
        self.visual = None
        texts = {e.episode_id: e.text(config.parts) for e in self.episodes}
        self.vocab = InstructionVocab(list(texts.values()))
        self._encoded = {k: self.vocab.encode(t, MAX_INSTRUCTION_TOKENS) for k, t in texts.items()}
        self._encoded_rows = np.stack([self._encoded[e.episode_id] for e in self.episodes])  # row i: episode i
        self._instructions = np.zeros((num_slots, MAX_INSTRUCTION_TOKENS), dtype=np.int64)
        self.k = self.batch.k
        d = self.batch.feature_dim
        self.single_action = spaces.Discrete(self.k + 1)
        self.single_obs = spaces.Dict({
            "instruction": spaces.Box(0, len(self.vocab), (MAX_INSTRUCTION_TOKENS,), np.int64),
            "panorama": spaces.Box(-1.0, 1.0, (N_VIEWS, d), np.float32),
            "compass": spaces.Box(0.0, 2 * np.pi, (1,), np.float32),
            "candidate_heading": spaces.Box(-np.pi, np.pi, (self.k,), np.float32),
            "candidate_distance": spaces.Box(0.0, MAX_STEP_DISTANCE, (self.k,), np.float32),
            "candidate_mask": spaces.MultiBinary(self.k),
            "candidate_features": spaces.Box(-1.0, 1.0, (self.k, d), np.float32),
        })  # fmt: skip
        if self._with_text:
            longest = max(len(t) for t in texts.values())
            charset = INSTRUCTION_CHARSET | {c for t in texts.values() for c in t}
            self.single_obs.spaces["instruction_text"] = spaces.Text(
                max(MIN_INSTRUCTION_CHARS, longest), min_length=0, charset="".join(sorted(charset))
            )

    def _observe(self) -> dict[str, np.ndarray]:
        o = self.batch.observe()
        out = {
            "instruction": self._instructions.copy(),
            "panorama": o["panorama"],
            "compass": np.minimum(o["compass"], np.float32(2 * np.pi))[:, None],
            "candidate_heading": o["candidate_heading"],
            "candidate_distance": o["candidate_distance"],
            "candidate_mask": o["candidate_mask"].astype(np.int8),
            "candidate_features": o["candidate_features"],
        }
        if self._with_text:
            out["instruction_text"] = o["instruction_text"]  # (B,) object array of str, a new one each call
        return out


def _street_kwargs(env: _StreetCore, kwargs: dict[str, Any]) -> dict[str, Any]:
    kwargs.pop("task", None)
    env._city = str(kwargs.pop("city", "gridport"))
    style = str(kwargs.pop("instructions", "google"))
    from lingonav.language.route_instructions import STYLES

    if style not in STYLES:
        raise gym.error.Error(f"instructions={style!r}; choose from {', '.join(STYLES)}")
    env._instructions_style = style
    with_text = kwargs.pop("instruction_text", False)
    if not isinstance(with_text, (bool, np.bool_)):
        raise TypeError(f"instruction_text must be True or False, not {with_text!r}")
    env._with_text = bool(with_text)
    kwargs.setdefault("sensors", ())
    kwargs.setdefault("houses", DEFAULT_REGIONS)
    kwargs.setdefault("episodes_per_house", DEFAULT_ROUTES_PER_REGION)
    kwargs.setdefault("max_candidates", MAX_CANDIDATES)
    return kwargs


class StreetEnv(_StreetCore, NavEnv):
    """``lingonav/Street-v0``, one episode at a time (see the module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__("street", **_street_kwargs(self, kwargs))


class StreetVectorEnv(_StreetCore, NavVectorEnv):
    """``num_envs`` street episodes stepped together in one process, next-step autoreset."""

    def __init__(self, num_envs: int = 4, **kwargs: Any) -> None:
        super().__init__("street", num_envs, **_street_kwargs(self, kwargs))


__all__ = ["ENV_ID", "StreetEnv", "StreetVectorEnv", "street_world"]
