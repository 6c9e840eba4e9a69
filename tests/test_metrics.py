"""Hand-computed values, conventions, edge cases and properties of lingonav.evaluation.metrics."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from lingonav.evaluation import metrics as M
from lingonav.world.navgraph import NavGraph

INF = math.inf


def line_graph() -> NavGraph:
    """0 -1m- 1 -1m- 2, plus 3 hanging off 1 at 1 m (a side room)."""
    pos = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [1, 1, 0]], dtype=float)
    return NavGraph(["a", "b", "c", "d"], pos, [(0, 1), (1, 2), (1, 3)], symmetric=True)


def naive_dtw(cost: np.ndarray) -> float:
    """Textbook O(nm) DTW with an inf-padded table (the recurrence of Ilharco et al.'s dtw.py)."""
    n, m = cost.shape
    table = np.full((n + 1, m + 1), np.inf)
    table[0, 0] = 0.0
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            table[i, j] = cost[i - 1, j - 1] + min(table[i - 1, j], table[i, j - 1], table[i - 1, j - 1])
    return float(table[n, m])


# --- success, errors, lengths -------------------------------------------------------------------
def test_success_strict_by_default_and_inclusive_option():
    assert M.success(2.999) == 1.0
    assert M.success(3.0) == 0.0  # eval.py: nav_error < 3
    assert M.success(3.0, inclusive=True) == 1.0
    assert M.success(INF) == 0.0
    assert M.success(40.0, 40.0, inclusive=True) == 1.0  # street tasks
    np.testing.assert_array_equal(M.success([0.0, 3.0, 5.0]), [1.0, 0.0, 0.0])


def test_navigation_and_oracle_error_single_and_segmented():
    d = [7.0, 2.0, 4.0]
    assert M.navigation_error(d) == 4.0
    assert M.oracle_error(d) == 2.0
    assert M.oracle_success(d) == 1.0
    assert M.success(M.navigation_error(d)) == 0.0
    many = [7.0, 2.0, 4.0, 5.0, 1.0]
    np.testing.assert_array_equal(M.navigation_error(many, lengths=[3, 1, 1]), [4.0, 5.0, 1.0])
    np.testing.assert_array_equal(M.oracle_error(many, lengths=[3, 1, 1]), [2.0, 5.0, 1.0])
    # A one-node path (agent stops at once) is scored where it stands.
    assert M.navigation_error([3.5]) == 3.5 and M.oracle_error([3.5]) == 3.5
    # The oracle radius uses the same convention as SR.
    assert M.oracle_success([5.0, 3.0]) == 0.0
    assert M.oracle_success([5.0, 3.0], inclusive=True) == 1.0
    # An unreachable goal: inf, never NaN.
    assert M.navigation_error([INF, INF]) == INF and M.oracle_success([INF]) == 0.0


def test_segments_validate_lengths():
    with pytest.raises(ValueError, match="sum"):
        M.navigation_error([1.0, 2.0], lengths=[3])
    with pytest.raises(ValueError, match="at least one step"):
        M.oracle_error([1.0], lengths=[1, 0])


def test_step_distances_and_trajectory_length_on_graph_and_grid():
    g = line_graph()
    path = [0, 0, 1, 3, 3, 1, 2]  # turn in place, into the side room and back out, on to c
    steps = M.step_distances(path, g.distances)
    np.testing.assert_allclose(steps, [0, 0, 1, 1, 0, 1, 1])
    assert M.trajectory_length(steps) == pytest.approx(4.0)
    # Hop-count convention: the same walk counted in edges.
    assert M.trajectory_length(M.step_distances(path, g.hop_distances)) == 4.0
    # Euclidean positions (grid tasks): a 3-4-5 triangle's legs.
    assert M.trajectory_length(M.step_distances([[0, 0], [3, 0], [3, 4]])) == pytest.approx(7.0)
    np.testing.assert_allclose(M.trajectory_length([0, 1, 2, 0, 5], lengths=[3, 2]), [3.0, 5.0])


def test_distance_to_goal_takes_the_nearest_of_several_goals():
    g = line_graph()
    np.testing.assert_allclose(M.distance_to_goal([0, 1, 2], [2], g.distances), [2, 1, 0])
    np.testing.assert_allclose(M.distance_to_goal([0, 1, 2], [2, 3], g.distances), [2, 1, 0])
    np.testing.assert_allclose(M.distance_to_goal([3, 0], [2, 0], g.distances), [2, 0])
    with pytest.raises(ValueError):
        M.distance_to_goal([0], [], g.distances)


# --- SPL family ---------------------------------------------------------------------------
def test_spl_hand_values_and_degenerate_cases():
    assert M.spl(1.0, 5.0, 10.0) == pytest.approx(0.5)
    assert M.spl(1.0, 5.0, 5.0) == 1.0
    assert M.spl(1.0, 5.0, 4.0) == 1.0  # max(p, l): walking less than l cannot beat 1
    assert M.spl(0.0, 5.0, 5.0) == 0.0
    assert M.spl(1.0, 0.0, 0.0) == 1.0  # start is the goal and the agent stays
    assert M.spl(1.0, 0.0, 2.0) == 0.0  # start is the goal but the agent wandered: l/p = 0
    assert M.spl(0.0, INF, 3.0) == 0.0  # unreachable goal
    assert M.spl(1.0, INF, INF) == 0.0  # not NaN even if a caller says success
    np.testing.assert_allclose(M.spl([1, 1, 0], [2, 4, 4], [4, 4, 4]), [0.5, 1.0, 0.0])


def test_soft_spl_hand_values_and_degenerate_cases():
    # progress 1 - 4/10 = 0.6, efficiency 10/20.
    assert M.soft_spl(4.0, 10.0, 20.0) == pytest.approx(0.3)
    assert M.soft_spl(12.0, 10.0, 5.0) == 0.0  # ended farther than it began
    assert M.soft_spl(0.0, 10.0, 10.0) == 1.0
    assert M.soft_spl(0.0, 0.0, 0.0) == 1.0  # start = goal, stayed
    assert M.soft_spl(1.0, 0.0, 1.0) == 0.0  # start = goal, left it
    assert M.soft_spl(INF, INF, 3.0) == 0.0
    # A separate shortest length (e.g. to the nearest of several goals).
    assert M.soft_spl(5.0, 10.0, 16.0, shortest_length=8.0) == pytest.approx(0.5 * 0.5)


def test_nonstop_spl_takes_the_first_step_inside_the_radius():
    d = [5.0, 2.5, 0.5, 4.0]  # enters the radius at t = 1, leaves again, never stops inside
    assert M.nonstop_spl(d, [0, 1, 1, 1], 2.0) == 1.0  # walked 1 <= l = 2
    assert M.nonstop_spl(d, [0, 3, 1, 1], 2.0) == pytest.approx(2 / 3)  # best of 2/3 (t=1), 2/4 (t=2)
    assert M.spl(M.success(M.navigation_error(d)), 2.0, 6.0) == 0.0  # ordinary SPL: it did not stop there
    assert M.nonstop_spl([5.0, 4.0], [0, 1], 3.0) == 0.0  # never inside
    assert M.nonstop_spl([5.0, 3.0], [0, 2], 2.0) == 0.0
    assert M.nonstop_spl([5.0, 3.0], [0, 2], 2.0, inclusive=True) == 1.0
    assert M.nonstop_spl([0.0], [0.0], 0.0) == 1.0  # start at the goal
    # Segmented: the running length restarts per episode.
    out = M.nonstop_spl([5, 2, 5, 1], [0, 4, 0, 4], [2.0, 4.0], lengths=[2, 2])
    np.testing.assert_allclose(out, [0.5, 1.0])


# --- DTW family and CLS ---------------------------------------------------------------------
def test_dtw_hand_values():
    assert M.dtw([[0.0, 1.0], [1.0, 0.0]]) == 0.0
    # Diagonal 1 + 4 = 5 beats 1 + 2 + 4 and 1 + 3 + 4.
    assert M.dtw([[1.0, 2.0], [3.0, 4.0]]) == 5.0
    assert M.dtw([[2.0]]) == 2.0
    # One predicted node against three reference nodes: every cost is paid.
    assert M.dtw([[1.0, 2.0, 3.0]]) == 6.0


def test_ndtw_and_sdtw_match_the_dtw_py_doctest():
    # Ilharco et al.'s doctest on a 3x4 grid graph: prediction goes straight, reference bends.
    pred = [(0, 0), (1, 0), (2, 0), (3, 0)]
    ref = [(0, 0), (1, 0), (2, 1), (3, 2)]
    manhattan = np.array([[abs(p[0] - r[0]) + abs(p[1] - r[1]) for r in ref] for p in pred], dtype=float)
    d = M.dtw(manhattan)
    assert d == 3.0
    nd = M.ndtw(d, len(ref))
    assert nd == pytest.approx(0.77880078307140488)
    final = manhattan[-1, -1]  # 2 <= 3: success
    assert M.sdtw(nd, final) == pytest.approx(0.77880078307140488)
    prefix = manhattan[:2]
    assert M.sdtw(M.ndtw(M.dtw(prefix), len(ref)), prefix[-1, -1]) == 0.0


def test_sdtw_success_convention():
    assert M.sdtw(0.8, 3.0) == 0.8  # dtw.py: <= d_th
    assert M.sdtw(0.8, 3.0, inclusive=False) == 0.0  # SR's strict <
    assert M.sdtw(0.8, INF) == 0.0


def test_ndtw_repeated_viewpoints_kept_or_collapsed():
    g = line_graph()
    pred = [0, 1, 3, 3, 1, 2]  # looks into the side room d and turns there once
    ref = [0, 1, 2]
    # Kept: both copies of d align with b at 1 m each -> DTW 2.
    assert M.ndtw_on_graph(pred, ref, g.distances) == pytest.approx(math.exp(-2 / 9))
    # Collapsed: d once -> DTW 1.
    assert M.ndtw_on_graph(pred, ref, g.distances, collapse=True) == pytest.approx(math.exp(-1 / 9))
    # Repeats on the path itself cost nothing either way.
    assert M.ndtw_on_graph([0, 0, 1, 1, 2], ref, g.distances) == 1.0
    assert M.ndtw_on_graph(ref, ref, g.distances) == 1.0


def test_ndtw_with_hop_distances():
    g = line_graph()
    # On hop distances every edge counts 1 whatever its length.
    assert M.ndtw_on_graph([0, 3], [0, 1, 2], g.hop_distances, threshold=1.0) == pytest.approx(math.exp(-(0 + 1 + 2) / 3))


def test_path_coverage_and_cls_hand_values():
    g = line_graph()
    ref, pred = [0, 1, 2], [0, 1]
    cost = g.distances[np.ix_(pred, ref)]
    pc = M.path_coverage(cost)
    assert pc == pytest.approx((2 + math.exp(-1 / 3)) / 3)  # c is 1 m from the prediction
    assert pc == pytest.approx(0.9055104368579298)
    # EPL = 2 * PC = 1.8110, PL(P) = 1 -> LS = 1.8110 / (1.8110 + 0.8110) = 0.69069
    assert M.cls(pc, 1.0, 2.0) == pytest.approx(0.625427991039255)
    assert M.cls_on_graph(pred, ref, g.distances) == pytest.approx(0.625427991039255)
    assert M.cls_on_graph(ref, ref, g.distances) == 1.0
    # Repeats change neither coverage nor length.
    assert M.cls_on_graph([0, 0, 1, 1], ref, g.distances) == pytest.approx(0.625427991039255)


def test_cls_degenerate_cases():
    assert M.cls(1.0, 0.0, 0.0) == 1.0  # one-node reference, agent stays on it
    assert M.cls(1.0, 2.0, 0.0) == 0.0  # one-node reference, agent wandered off and back
    assert M.cls(0.0, 5.0, 5.0) == 0.0  # unreachable: coverage exp(-inf) = 0
    assert M.cls(0.0, 0.0, 0.0) == 0.0
    assert M.path_coverage([[INF, INF]]) == 0.0


def test_dtw_blocks_agree_with_single_calls_and_validate():
    rng = np.random.default_rng(3)
    shapes = [(1, 1), (3, 2), (2, 5), (6, 4)]
    blocks = [rng.uniform(0, 5, size=s) for s in shapes]
    dtw, cov = M.dtw_and_coverage_blocks(np.concatenate([b.ravel() for b in blocks]), [s[0] for s in shapes], [s[1] for s in shapes])
    for b, d, c in zip(blocks, dtw, cov):
        assert d == pytest.approx(naive_dtw(b))
        assert c == pytest.approx(np.mean(np.exp(-b.min(axis=0) / 3.0)))
    with pytest.raises(ValueError):
        M.dtw_and_coverage_blocks(np.zeros(3), [2], [2])
    with pytest.raises(ValueError):
        M.dtw_and_coverage_blocks(np.zeros(0), [0], [1])
    with pytest.raises(ValueError):
        M.dtw(np.zeros(3))


# --- imitation -----------------------------------------------------------------------------
def test_action_accuracy_step_and_episode_averages():
    pred, expert = [1, 1, 0, 2], [1, 0, 0, 1]
    assert M.action_accuracy(pred, expert) == 0.5
    assert M.action_accuracy(pred, expert, [3, 1], average="episode") == pytest.approx((2 / 3 + 0) / 2)
    # An episode without steps does not count in the episode average.
    assert M.action_accuracy(pred, expert, [3, 0, 1], average="episode") == pytest.approx(1 / 3)
    assert M.action_accuracy([], []) == 0.0
    assert M.action_accuracy([], [], [0], average="episode") == 0.0
    with pytest.raises(ValueError):
        M.action_accuracy([1], [1, 2])
    with pytest.raises(ValueError):
        M.action_accuracy([1], [1], average="episode")
    with pytest.raises(ValueError):
        M.action_accuracy([1], [1], [1], average="macro")


# --- bootstrap -------------------------------------------------------------------------------
def test_summarize_matches_a_plain_bootstrap_with_the_same_draws():
    values = np.random.default_rng(1).normal(size=57)
    got = M.summarize(values, n_boot=400, seed=7)
    draws = np.random.default_rng(7).integers(0, len(values), size=(400, len(values)))
    means = values[draws].mean(axis=1)
    assert got.mean == pytest.approx(values.mean())
    assert got.lo == pytest.approx(np.quantile(means, 0.025))
    assert got.hi == pytest.approx(np.quantile(means, 0.975))
    mean, lo, hi = got  # unpacks as (mean, lo, hi)
    assert lo < mean < hi
    assert M.summarize(values, n_boot=400, seed=7) == got  # deterministic
    assert M.summarize(values, n_boot=400, seed=8) != got


def test_summarize_edge_cases():
    assert M.summarize([2.0, 2.0, 2.0]) == (2.0, 2.0, 2.0)
    assert M.summarize([0.25]) == (0.25, 0.25, 0.25)
    s = M.summarize([1.0, INF, 2.0], n_boot=200)
    assert s.mean == INF and not math.isnan(s.lo) and not math.isnan(s.hi)
    with pytest.raises(ValueError):
        M.summarize([])
    wide = M.summarize(np.r_[np.zeros(50), np.ones(50)], confidence=0.99)
    narrow = M.summarize(np.r_[np.zeros(50), np.ones(50)], confidence=0.5)
    assert wide.lo < narrow.lo < 0.5 < narrow.hi < wide.hi


def test_summarize_many_shares_resamples():
    x = np.random.default_rng(0).uniform(size=30)
    both = M.summarize_many({"a": x, "b": 2 * x}, n_boot=300, seed=4)
    assert tuple(both["a"]) == pytest.approx(tuple(M.summarize(x, n_boot=300, seed=4)))
    assert both["b"].lo == pytest.approx(2 * both["a"].lo) and both["b"].hi == pytest.approx(2 * both["a"].hi)
    with pytest.raises(ValueError):
        M.summarize_many({"a": [1.0], "b": [1.0, 2.0]})


# --- properties -------------------------------------------------------------------------------
dist = st.floats(0.0, 50.0, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(dist, dist, dist), min_size=1, max_size=40))
def test_property_spl_never_exceeds_success(rows):
    d_final, shortest, extra = (np.array(c) for c in zip(*rows))
    walked = shortest + extra  # an agent cannot walk less than the shortest path to where it stops
    sr = M.success(d_final)
    spl = M.spl(sr, shortest, walked)
    assert np.all(spl <= sr) and np.all(spl >= 0)
    assert M.summarize(spl).mean <= M.summarize(sr).mean + 1e-12


@settings(max_examples=200, deadline=None)
@given(arrays(np.float64, st.tuples(st.integers(1, 8), st.integers(1, 8)), elements=st.floats(0.0, 30.0)))
def test_property_dtw_is_the_textbook_recurrence_and_ndtw_in_unit_interval(cost):
    d = M.dtw(cost)
    assert d == pytest.approx(naive_dtw(cost))
    nd = M.ndtw(d, cost.shape[1])
    assert 0.0 <= nd <= 1.0
    assert 0.0 <= M.path_coverage(cost) <= 1.0


@st.composite
def graph_and_walk(draw):
    n = draw(st.integers(2, 9))
    # A random connected graph: a random spanning tree plus a few chords.
    rng = np.random.default_rng(draw(st.integers(0, 2**31 - 1)))
    edges = [(int(rng.integers(0, i)), i) for i in range(1, n)]
    edges += [tuple(int(v) for v in rng.choice(n, 2, replace=False)) for _ in range(draw(st.integers(0, n)))]
    g = NavGraph([f"v{i}" for i in range(n)], rng.uniform(0, 10, size=(n, 3)), edges, symmetric=True)
    walk = [int(rng.integers(0, n))]
    for _ in range(draw(st.integers(0, 10))):
        nbrs = g.neighbor_indices(walk[-1])
        walk.append(int(rng.choice(nbrs)) if draw(st.booleans()) else walk[-1])
    return g, walk


@settings(max_examples=100, deadline=None)
@given(graph_and_walk(), st.booleans())
def test_property_reference_scores_one_and_nonstop_spl_bounds_spl(gw, collapse):
    g, walk = gw
    assert M.ndtw_on_graph(walk, walk, g.distances, collapse=collapse) == 1.0
    assert M.cls_on_graph(walk, walk, g.distances) == pytest.approx(1.0)
    goal = walk[-1]
    shortest = g.distances[walk[0], goal]
    steps = M.step_distances(walk, g.distances)
    d = M.distance_to_goal(walk, [goal], g.distances)
    stop_spl = M.spl(M.success(M.navigation_error(d)), shortest, M.trajectory_length(steps))
    assert M.nonstop_spl(d, steps, shortest) >= stop_spl - 1e-12
    other = [walk[0]] + list(g.shortest_path_indices(walk[0], (goal + 1) % len(g)))[1:]
    assert 0.0 <= M.ndtw_on_graph(other, walk, g.distances, collapse=collapse) <= 1.0


# --- Wilson intervals for rates -----------------------------------------------------------------
Z95 = 1.959963984540054  # Phi^-1(0.975)


def wilson_by_hand(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return centre - half, centre + half


def test_wilson_interval_hand_computed():
    lo, hi = M.wilson_interval(0, 120)
    assert lo == 0.0 and hi == pytest.approx(Z95**2 / (120 + Z95**2)) and hi == pytest.approx(0.0310, abs=5e-5)
    assert M.wilson_interval(60, 120) == pytest.approx(wilson_by_hand(60, 120))
    assert M.wilson_interval(60, 120) == pytest.approx((0.41194, 0.58806), abs=1e-5)
    assert M.wilson_interval(120, 120) == pytest.approx((120 / (120 + Z95**2), 1.0))
    # A published value: 1 of 10 gives [0.018, 0.404] (Brown, Cai & DasGupta, 2001; Newcombe, 1998).
    assert M.wilson_interval(1, 10) == pytest.approx((0.0179, 0.4042), abs=1e-4)
    assert M.wilson_interval(7, 31, 0.9) == pytest.approx(wilson_by_hand(7, 31, 1.6448536269514722))
    # Symmetric in successes and failures; wider with more confidence, narrower with more trials.
    lo, hi = M.wilson_interval(3, 40)
    assert (1 - hi, 1 - lo) == pytest.approx(M.wilson_interval(37, 40))
    assert M.wilson_interval(3, 40, 0.99)[1] > hi and M.wilson_interval(30, 400)[1] < hi
    for bad in ((1, 0), (-1, 5), (6, 5), (1.5, 5), (1, 2.5)):
        with pytest.raises(ValueError):
            M.wilson_interval(*bad)
    with pytest.raises(ValueError):
        M.wilson_interval(1, 5, confidence=1.0)


def test_summarize_uses_wilson_for_rates_and_bootstrap_otherwise():
    s = M.summarize(np.zeros(120))  # the percentile bootstrap would say [0, 0]
    assert s.method == "wilson" and s.mean == 0.0 and s.lo == 0.0 and s.hi == pytest.approx(0.0310, abs=5e-5)
    mean, lo, hi = s  # still unpacks as (mean, lo, hi)
    assert (mean, lo, hi) == s and s.to_dict() == {"mean": 0.0, "lo": 0.0, "hi": s.hi, "method": "wilson"}
    half = M.summarize(np.r_[np.ones(60), np.zeros(60)])
    assert tuple(half) == pytest.approx((0.5, *wilson_by_hand(60, 120)))
    assert M.summarize(np.zeros(120), method="bootstrap") == (0.0, 0.0, 0.0)
    assert M.summarize(np.zeros(120), method="bootstrap").method == "bootstrap"
    assert M.summarize([0.5, 1.0, 0.0]).method == "bootstrap"
    with pytest.raises(ValueError, match="'value'"):
        M.summarize([0.5, 1.0], method="wilson")
    with pytest.raises(ValueError):
        M.summarize([1.0], method="clopper")
    # Mixed columns: the rate gets Wilson; the bootstrapped column is the same with or without it.
    rng = np.random.default_rng(3)
    sr, ne = (rng.uniform(size=80) < 0.2).astype(float), rng.exponential(3.0, 80)
    both = M.summarize_many({"SR": sr, "NE": ne}, n_boot=300, seed=2)
    assert both["SR"].method == "wilson" and both["NE"].method == "bootstrap"
    assert tuple(both["SR"]) == pytest.approx((sr.mean(), *wilson_by_hand(int(sr.sum()), 80)))
    assert tuple(both["NE"]) == pytest.approx(tuple(M.summarize(ne, n_boot=300, seed=2)), rel=1e-12)
    forced = M.summarize_many({"SR": sr, "NE": ne}, n_boot=300, seed=2, method={"SR": "bootstrap"})
    assert forced["SR"].method == "bootstrap" and tuple(forced["NE"]) == pytest.approx(tuple(both["NE"]), rel=1e-12)


def test_metric_summary_keeps_its_method():
    import copy
    import pickle

    s = M.MetricSummary(0.25, 0.1, 0.4, "wilson")
    assert pickle.loads(pickle.dumps(s)).method == "wilson" and copy.deepcopy(s).method == "wilson"
    assert s._replace(hi=0.5) == (0.25, 0.1, 0.5) and s._replace(hi=0.5).method == "wilson"
    assert M.MetricSummary(1.0, 1.0, 1.0).method == "bootstrap" and "wilson" in repr(s)
    with pytest.raises(ValueError):
        M.MetricSummary(0.0, 0.0, 0.0, "normal")


def test_navnf_rates_get_wilson_intervals():
    from lingonav.evaluation.navnf_metrics import summarize_navnf

    rows = []
    for i in range(40):
        feasible = i % 2 == 0
        rows.append({"feasible": feasible, "answer": "stop" if feasible or i % 4 == 1 else "not_found",
                     "reached": i % 5 != 0, "correct": i % 3 == 0, "p_reach": 1.0 + i % 3, "l_reach": 1.0,
                     "p_explore": 2.0, "l_explore": 2.0, "coverage": 0.5})  # fmt: skip
    s = summarize_navnf(rows, n_boot=100)
    assert s["reach_sr"].method == "wilson" and tuple(s["reach_sr"]) == pytest.approx((32 / 40, *wilson_by_hand(32, 40)))
    n_found = sum(1 for r in rows if not r["feasible"] and r["answer"] == "not_found")  # over the 20 infeasible
    assert tuple(s["found_sr"]) == pytest.approx((n_found / 20, *wilson_by_hand(n_found, 20)))
    k = sum(1 for r in rows if r["reached"] and r["correct"])
    assert tuple(s["reach_found_sr"]) == pytest.approx((k / 40, *wilson_by_hand(k, 40)))
    assert s["reach_spl"].method == "bootstrap" and s["coverage"].method == "bootstrap"


# --- paired differences over clusters --------------------------------------------------------------
def naive_cluster_bootstrap(a, b, clusters, n_boot, seed, confidence=0.95):
    """Resample whole clusters with replacement, pool their paired differences, take quantiles."""
    d = np.asarray(a, float) - np.asarray(b, float)
    labels = sorted(set(clusters))
    members = [np.flatnonzero(np.asarray(clusters) == c) for c in labels]
    draws = np.random.default_rng(seed).integers(0, len(labels), size=(n_boot, len(labels)))
    stats = [np.concatenate([d[members[c]] for c in row]).mean() for row in draws]
    alpha = (1 - confidence) / 2
    return d.mean(), np.quantile(stats, alpha), np.quantile(stats, 1 - alpha)


def test_cluster_bootstrap_diff_hand_computed():
    # House A: a beats b on both episodes (d = 1, 1); house B: no difference (d = 0, 0).
    a, b, houses = [1, 1, 0, 1], [0, 0, 0, 1], ["A", "A", "B", "B"]
    s = M.cluster_bootstrap_diff(a, b, houses, n_boot=2000, seed=0)
    # Resamples are AA (1), AB or BA (0.5), BB (0): the 2.5% / 97.5% quantiles are 0 and 1.
    assert s.method == "cluster_bootstrap" and tuple(s) == (0.5, 0.0, 1.0)
    # Unequal house sizes: the resampled statistic is the episode mean over the drawn houses.
    rng = np.random.default_rng(4)
    houses = rng.choice(["h0", "h1", "h2", "h3", "h4"], size=60)
    a, b = rng.uniform(size=60), rng.uniform(size=60) * 0.8
    got = M.cluster_bootstrap_diff(a, b, houses, n_boot=300, seed=11)
    assert tuple(got) == pytest.approx(naive_cluster_bootstrap(a, b, list(houses), 300, 11))
    assert M.paired_difference(a, b, houses, n_boot=300, seed=11) == got
    assert M.cluster_bootstrap_diff(a, b, houses, n_boot=300, seed=11) == got  # deterministic
    for bad in (([1.0], [1.0], ["A"]), ([1.0, 2.0], [1.0], ["A", "B"]), ([np.inf, 1.0], [np.inf, 1.0], ["A", "B"])):
        with pytest.raises(ValueError):
            M.cluster_bootstrap_diff(*bad)


def test_cluster_bootstrap_is_wider_when_houses_differ():
    # Ten houses, each with its own effect of a over b: episodes within a house are correlated,
    # so resampling episodes understates the uncertainty that resampling houses shows.
    rng = np.random.default_rng(0)
    houses = np.repeat(np.arange(10), 30)
    effect = rng.normal(0.1, 0.3, 10)[houses]
    b = rng.uniform(size=300)
    a = b + effect + rng.normal(0, 0.01, 300)
    per_house = M.cluster_bootstrap_diff(a, b, houses, n_boot=500, seed=1)
    per_episode = M.paired_difference(a, b, n_boot=500, seed=1)
    assert per_house.mean == pytest.approx(per_episode.mean)
    assert per_house.hi - per_house.lo > 3 * (per_episode.hi - per_episode.lo)


def test_paired_difference_is_never_a_wilson_interval():
    same = np.r_[np.ones(30), np.zeros(30)]
    s = M.paired_difference(same, same)  # every difference is 0 (all in {0, 1}), still not a rate
    assert s.method == "bootstrap" and tuple(s) == (0.0, 0.0, 0.0)
    a = (np.random.default_rng(2).uniform(size=50) < 0.5).astype(float)
    assert M.paired_difference(a, 1 - a, n_boot=200, seed=3) == M.summarize(2 * a - 1, n_boot=200, seed=3, method="bootstrap")


# --- the NumPy paths of the evaluation (issue 21): same numbers as the compiled ones ----------------------
def test_indexed_dtw_and_coverage_are_the_compiled_blocks_bit_for_bit():
    rng = np.random.default_rng(5)
    n = 25
    table = rng.uniform(0, 9, size=(n, n))
    table[rng.uniform(size=(n, n)) < 0.05] = INF  # unreachable pairs
    rows = np.r_[rng.integers(1, 14, 300), [1, 1, 40]]  # short paths, one-node paths, one long one
    cols = np.r_[rng.integers(1, 8, 300), [1, 6, 2]]
    q = rng.integers(0, n, int(rows.sum()))
    r = rng.integers(0, n, int(cols.sum()))
    dtw, cov = M.dtw_and_coverage_indexed(table.ravel(), q * n, rows, r, cols)
    qs, rs = np.cumsum(rows) - rows, np.cumsum(cols) - cols
    blocks = [table[q[qs[b] : qs[b] + rows[b]]][:, r[rs[b] : rs[b] + cols[b]]] for b in range(len(rows))]
    want_dtw, want_cov = M.dtw_and_coverage_blocks(np.concatenate([c.ravel() for c in blocks]), rows, cols)
    np.testing.assert_array_equal(dtw, want_dtw)
    np.testing.assert_array_equal(cov, want_cov)
    assert dtw[-3] == table[q[qs[-3]], r[rs[-3]]] and np.isinf(want_dtw).any()
    assert all(d == pytest.approx(naive_dtw(c)) for d, c in zip(dtw[:20], blocks[:20]))
    assert [len(x) for x in M.dtw_and_coverage_indexed(np.zeros(1), [], [], [], [])] == [0, 0]
    for bad in (([0], [2], [0], [1]), ([0], [0], [0], [1]), ([0], [1], [0, 0], [1])):
        with pytest.raises(ValueError):
            M.dtw_and_coverage_indexed(np.zeros(4), *bad)


def test_bootstrap_streams_the_same_draws_in_blocks_of_any_size(monkeypatch):
    from lingonav.metrics.core import _bootstrap_count_blocks, _bootstrap_counts

    draws = np.random.default_rng(9).integers(0, 37, size=(50, 37))
    whole = np.stack([np.bincount(row, minlength=37) for row in draws]).astype(float)
    for cells in (1, 37, 100, 37 * 50, 10**6):
        blocks = list(_bootstrap_count_blocks(37, 50, np.random.default_rng(9), block_cells=cells))
        assert [b[0] for b in blocks] == list(range(0, 50, len(blocks[0][1])))
        np.testing.assert_array_equal(np.concatenate([b[1] for b in blocks]), whole)
    np.testing.assert_array_equal(_bootstrap_counts(37, 50, np.random.default_rng(9)), whole)
    rng = np.random.default_rng(4)
    metrics = {"TL": rng.gamma(2.0, 3.0, 900), "NE": np.r_[rng.uniform(0, 9, 899), INF], "SR": rng.uniform(size=900) < 0.6}
    one_block = M.summarize_many(metrics, n_boot=400, seed=2)
    from lingonav.metrics import core

    monkeypatch.setattr(core, "BOOTSTRAP_SINGLE_BLOCK_CELLS", 0)
    monkeypatch.setattr(core, "BOOTSTRAP_BLOCK_CELLS", 2000)  # 2 resamples per block
    assert len(list(core._bootstrap_count_blocks(900, 400, np.random.default_rng(2)))) == 200
    streamed = M.summarize_many(metrics, n_boot=400, seed=2)
    for k in metrics:
        assert tuple(streamed[k]) == pytest.approx(tuple(one_block[k]), rel=1e-12, abs=1e-12), k
        assert streamed[k].method == one_block[k].method
    assert one_block["NE"].hi == INF and one_block["SR"].method == "wilson"


def test_percentile_interval_is_numpys_linear_quantile():
    from lingonav.metrics.core import _linear_quantile, _quantiles

    rng = np.random.default_rng(11)
    for n in (1, 2, 3, 10, 39, 40, 999, 1000):
        for x in (rng.normal(size=(n, 3)) * 1e3, rng.integers(0, 4, (n, 3)).astype(float)):
            ordered = np.sort(x, axis=0)
            for q in (0.0, 0.005, 0.025, 0.05, 0.16, 0.5, 0.84, 0.975, 0.995, 1.0, rng.uniform()):
                np.testing.assert_array_equal(_linear_quantile(ordered, q), np.quantile(x, q, axis=0))
            alpha = (1.0 - 0.95) / 2.0  # as the intervals compute it (not exactly 0.025)
            lo, hi = _quantiles(x, 0.95)
            np.testing.assert_array_equal(np.stack([lo, hi]), np.quantile(x, [alpha, 1.0 - alpha], axis=0))
    with_inf = np.r_[np.zeros(9), INF][:, None]
    assert tuple(np.ravel(_quantiles(with_inf, 0.95))) == (0.0, INF)  # order statistics, as np.quantile's inverted_cdf


def test_normal_quantiles_of_the_usual_levels_are_scipys():
    from scipy.special import ndtri

    from lingonav.metrics.core import _Z_OF_CONFIDENCE, _z

    for c, z in _Z_OF_CONFIDENCE.items():
        assert z == float(ndtri(0.5 + c / 2.0)), c
    assert _z(0.9545) == float(ndtri(0.5 + 0.9545 / 2.0))  # any other level: SciPy, imported then


def test_metrics_import_no_numba_until_a_kernel_runs():
    import subprocess
    import sys

    code = ("import sys\nimport lingonav.evaluation.metrics as M\nbefore = 'numba' in sys.modules or 'scipy' in sys.modules\n"
            "import lingonav.metrics.core as core\nd = M.dtw([[1.0, 2.0], [3.0, 4.0]])\n"
            "print('RESULT', before, 'numba' in sys.modules, d, core._dtw_coverage_kernel.py_func.__name__)")
    out = subprocess.run([sys.executable, "-c", code], check=False, capture_output=True, text=True, timeout=300)
    assert "RESULT False True 5.0 _dtw_coverage_kernel" in out.stdout, out.stdout + out.stderr
