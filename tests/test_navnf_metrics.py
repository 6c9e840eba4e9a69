"""NAV-NF metrics on hand-built episodes, and the exact tour against exhaustive search."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lingonav.evaluation.navnf_metrics import (
    EpisodeTerms,
    episode_terms,
    explore_efficiency,
    found_f1,
    navnf_metrics,
    paired_cluster_difference,
    summarize_navnf,
    verdict,
    weighted_metrics,
)
from lingonav.experts.exploration import coverage, greedy_coverage_path, shortest_tour
from lingonav.metrics.core import MetricSummary, cluster_bootstrap_diff
from lingonav.world.navgraph import NavGraph

# A line graph 0 - 1 - 2 - 3 - 4 with 1 m edges; nodes 2, 3, 4 form the target room.
LINE = NavGraph([f"n{i}" for i in range(5)], np.array([[i, 0, 0] for i in range(5)], float),
                [(i, i + 1) for i in range(4)], symmetric=True)  # fmt: skip
ROOM = np.array([False, False, True, True, True])
# Three room objects: object 0 seen from node 2, object 1 from node 3, object 2 from node 4.
VIS = np.zeros((5, 3), dtype=bool)
VIS[2, 0] = VIS[3, 1] = VIS[4, 2] = True


def terms(walk, answer, feasible=False, goals=()):
    return episode_terms(walk, answer, feasible=feasible, room_mask=ROOM, goal_nodes=goals, distances=LINE.distances,
                         visible=VIS, room_objects=[0, 1, 2], l_reach=2.0, l_explore=2.0)  # fmt: skip


def test_perfect_search_scores_one():
    t = terms([0, 1, 2, 3, 4], "not_found")
    assert (t.reached, t.correct, t.p_reach, t.p_explore, t.coverage) == (True, True, 2.0, 2.0, 1.0)
    m = navnf_metrics([t])
    assert m["reach_sr"] == m["found_sr"] == m["reach_found_sr"] == m["reach_spl"] == 1.0
    assert m["found_f1"] == 1.0 and m["reach_found_spl"] == 1.0


def test_early_not_found_on_entering_is_punished_by_min_term():
    # Reaches the room and answers at once: p_explore = 0, so min(1, p/l) = 0.
    t = terms([0, 1, 2], "not_found")
    assert t.correct and t.reached and t.p_explore == 0.0
    assert t.coverage == pytest.approx(1 / 3)
    m = navnf_metrics([t])
    assert m["reach_found_sr"] == 1.0  # the success rate cannot see the shortcut...
    assert m["reach_found_spl"] == 0.0  # ...the min(1, p/l) term does


def test_half_search_scores_coverage_times_ratio():
    t = terms([0, 1, 2, 3], "not_found")  # p_e = 1 of l_e = 2; objects 0 and 1 of 3
    assert navnf_metrics([t])["reach_found_spl"] == pytest.approx((2 / 3) * 1.0 * 0.5)


def test_wandering_is_punished_by_max_term():
    t = terms([0, 1, 2, 3, 4, 3, 2, 3, 4], "not_found")  # p_e = 6, l_e = 2
    assert navnf_metrics([t])["reach_found_spl"] == pytest.approx(2 / 6)


def test_always_not_found_scores_zero_spl_and_f1_of_two_thirds():
    # One feasible and one infeasible episode; the agent answers NOT_FOUND at the start of both.
    inf = terms([0], "not_found")
    feas = terms([0], "not_found", feasible=True, goals=[4])
    m = navnf_metrics([inf, feas])
    assert m["found_sr"] == 1.0
    assert m["found_f1"] == pytest.approx(2 * 0.5 * 1.0 / 1.5)
    assert m["reach_sr"] == 0.0 and m["reach_found_sr"] == 0.0 and m["reach_found_spl"] == 0.0


def test_search_then_always_not_found_is_capped_by_f1():
    # A perfect searcher that answers NOT_FOUND on the feasible episode too: precision 1/2.
    inf = terms([0, 1, 2, 3, 4], "not_found")
    feas = terms([0, 1, 2, 3, 4], "not_found", feasible=True, goals=[4])
    m = navnf_metrics([inf, feas])
    assert m["found_f1"] == pytest.approx(2 / 3)
    assert m["reach_found_spl"] == pytest.approx(2 / 3)
    assert m["reach_found_sr"] == 0.5  # the feasible one is wrong


def test_feasible_stop_rules_and_never_reached():
    ok = terms([0, 1, 2, 3, 4], "stop", feasible=True, goals=[4])
    wrong_place = terms([0, 1, 2], "stop", feasible=True, goals=[4])
    never = terms([0, 1, 0, 1], "none", feasible=True, goals=[4])
    assert ok.correct and not wrong_place.correct and not never.correct
    assert never.reached is False and never.coverage == 0.0 and never.p_explore == 0.0 and never.p_reach == 3.0
    m = navnf_metrics([ok, wrong_place, never])
    assert m["reach_sr"] == pytest.approx(2 / 3)
    assert m["reach_found_sr"] == pytest.approx(1 / 3)
    assert np.isnan(m["found_sr"])  # no infeasible episode


def test_reach_spl_uses_length_to_first_room_viewpoint():
    t = terms([1, 0, 1, 2, 3], "not_found")  # walked 3 m to reach, the reach path is 2 m
    assert t.p_reach == 3.0
    assert navnf_metrics([t])["reach_spl"] == pytest.approx(2 / 3)


def test_f1_and_efficiency_edge_cases():
    assert found_f1(np.array([False, False]), np.array([True, False])) == 0.0
    assert found_f1(np.array([True]), np.array([True])) == 0.0  # no infeasible episode: no true positive
    np.testing.assert_allclose(explore_efficiency(np.array([0.0, 0.0, 1.0, 4.0]), np.array([0.0, 2.0, 2.0, 2.0])),
                               [1.0, 0.0, 0.5, 0.5])  # fmt: skip


def test_bootstrap_interval_contains_mean_and_is_deterministic():
    rng = np.random.default_rng(0)
    ts = []
    for k in range(40):
        walk = [0, 1, 2, 3, 4][: int(rng.integers(1, 6))]
        ts.append(terms(walk, "not_found" if k % 3 else "stop", feasible=bool(k % 2), goals=[4]))
    a = summarize_navnf(ts, n_boot=300, seed=1)
    b = summarize_navnf(ts, n_boot=300, seed=1)
    assert a == b
    for s in a.values():
        if np.isfinite(s.mean):
            assert s.lo <= s.mean + 1e-12 and s.mean <= s.hi + 1e-12
    assert a["reach_found_spl"].hi > a["reach_found_spl"].lo


def test_terms_round_trip_through_dicts():
    t = terms([0, 1, 2, 3], "not_found")
    assert navnf_metrics([t.as_dict()]) == navnf_metrics([t])
    assert isinstance(t, EpisodeTerms)


def test_rf_spl_over_all_episodes_is_the_papers_option():
    # Infeasible: full search (term 1); feasible: reached, searched half the room (term (2/3) * 0.5), STOP wrong place.
    inf = terms([0, 1, 2, 3, 4], "not_found")
    feas = terms([0, 1, 2, 3], "stop", feasible=True, goals=[4])
    f1 = 1.0  # one NOT_FOUND, correct; one infeasible episode
    assert navnf_metrics([inf, feas])["reach_found_spl"] == pytest.approx(f1 * 1.0)
    assert navnf_metrics([inf, feas], rf_spl_over="all")["reach_found_spl"] == pytest.approx(f1 * (1.0 + (2 / 3) * 0.5) / 2)
    assert summarize_navnf([inf, feas], n_boot=20, rf_spl_over="all")["reach_found_spl"].mean == pytest.approx(2 / 3)
    with pytest.raises(Exception, match="rf_spl_over"):
        navnf_metrics([inf], rf_spl_over="some")


def _random_terms(seed: int, n: int) -> list[EpisodeTerms]:
    rng = np.random.default_rng(seed)
    out = []
    for k in range(n):
        walk = [0, 1, 2, 3, 4, 3][: int(rng.integers(1, 7))]
        out.append(terms(walk, ("not_found", "stop", "none")[int(rng.integers(3))], feasible=bool(k % 2), goals=[4]))
    return out


def test_weighted_metrics_with_unit_weights_are_the_metrics():
    ts = _random_terms(3, 30)
    w = weighted_metrics(ts, np.ones((1, len(ts))))
    for k, v in navnf_metrics(ts).items():
        assert w[k][0] == pytest.approx(v, nan_ok=True), k
    for over in ("infeasible", "all"):
        assert weighted_metrics(ts, np.ones((1, len(ts))), over)["reach_found_spl"][0] == pytest.approx(navnf_metrics(ts, over)["reach_found_spl"])
    # Doubling every weight changes nothing; weight 2 on one episode is that episode counted twice.
    twice = weighted_metrics(ts, 2 * np.ones((1, len(ts))))
    assert all(twice[k][0] == pytest.approx(w[k][0], nan_ok=True) for k in w)
    dup = np.ones((1, len(ts)))
    dup[0, 4] = 2.0
    for k, v in navnf_metrics(ts + [ts[4]]).items():
        assert weighted_metrics(ts, dup)[k][0] == pytest.approx(v, nan_ok=True), k


def test_paired_cluster_difference_matches_the_cluster_bootstrap_on_means():
    a, b = _random_terms(1, 40), _random_terms(2, 40)
    b = [EpisodeTerms(**(t.as_dict() | {"feasible": u.feasible})) for t, u in zip(b, a)]
    houses = [f"h{k % 5}" for k in range(40)]
    d = paired_cluster_difference(a, b, houses, "reach_sr", n_boot=400, seed=7)
    ref = cluster_bootstrap_diff([t.reached for t in a], [t.reached for t in b], houses, n_boot=400, seed=7)
    assert (d.mean, d.lo, d.hi) == pytest.approx((ref.mean, ref.lo, ref.hi))
    spl_d = paired_cluster_difference(a, b, houses, "reach_found_spl", n_boot=200, seed=7)
    assert spl_d.mean == pytest.approx(navnf_metrics(a)["reach_found_spl"] - navnf_metrics(b)["reach_found_spl"])
    assert spl_d.lo <= spl_d.mean <= spl_d.hi
    same = paired_cluster_difference(a, a, houses, "coverage", n_boot=50)
    assert (same.mean, same.lo, same.hi) == (0.0, 0.0, 0.0) and verdict(same) == "undecided"
    with pytest.raises(ValueError, match="two clusters"):
        paired_cluster_difference(a, b, ["h"] * 40, "reach_sr")


def test_verdicts():
    assert verdict(MetricSummary(0.2, 0.1, 0.3)) == "holds" and verdict(MetricSummary(0.2, 0.1, 0.3), -1) == "reversed"
    assert verdict(MetricSummary(-0.2, -0.3, -0.1), -1) == "holds" and verdict(MetricSummary(-0.2, -0.3, -0.1)) == "reversed"
    assert verdict(MetricSummary(0.1, -0.1, 0.3)) == "undecided" and verdict(MetricSummary(0.1, float("nan"), float("nan"))) == "undecided"


# --- exact tours ----------------------------------------------------------------------------
def _exhaustive(d, start, targets):
    best = min(itertools.permutations(targets), key=lambda p: sum(d[a, b] for a, b in zip((start, *p[:-1]), p)))
    return sum(d[a, b] for a, b in zip((start, *best[:-1]), best))


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.integers(1, 7))
def test_held_karp_matches_exhaustive_search(seed, n_targets):
    rng = np.random.default_rng(seed)
    n = 9
    pts = rng.random((n, 2)) * 10
    # A random connected geometric graph: a spanning path plus random chords.
    perm = rng.permutation(n)
    edges = [(int(perm[i]), int(perm[i + 1])) for i in range(n - 1)] + [tuple(int(x) for x in rng.choice(n, 2, replace=False)) for _ in range(6)]
    g = NavGraph([str(i) for i in range(n)], np.c_[pts, np.zeros(n)], edges, symmetric=True)
    targets = [int(t) for t in rng.choice(np.arange(1, n), size=n_targets, replace=False)]
    hk = shortest_tour(g.distances, 0, targets)
    bf = shortest_tour(g.distances, 0, targets, method="brute_force")
    assert hk.length == pytest.approx(_exhaustive(g.distances, 0, targets))
    assert hk.order == bf.order and hk.length == pytest.approx(bf.length)
    assert sorted(hk.order) == sorted(targets)


def test_tour_on_a_line_goes_near_end_first_and_breaks_ties_by_order():
    tour = shortest_tour(LINE.distances, 3, [0, 4])
    assert tour.order == (4, 0) and tour.length == pytest.approx(5.0)
    # From 2, (0, 3, 4) and (3, 4, 0) are both 6 m: the lexicographically smaller order wins, in both solvers.
    for method in ("held_karp", "brute_force"):
        t = shortest_tour(LINE.distances, 2, [0, 4, 3], method=method)
        assert t.order == (0, 3, 4) and t.length == pytest.approx(6.0)


def test_greedy_explorer_stops_when_everything_is_seen():
    walk = greedy_coverage_path(LINE, VIS, 2, [0, 1], allowed=[2, 3, 4])
    assert walk == [2, 3]
    walk = greedy_coverage_path(LINE, VIS, 2, [0, 1, 2], allowed=[2, 3, 4])
    assert walk == [2, 3, 4] and coverage(VIS, walk, [0, 1, 2]) == 1.0
    # Nothing allowed beyond the start: it stays.
    assert greedy_coverage_path(LINE, VIS, 2, [0, 1, 2], allowed=[2]) == [2]
