"""Baseline for ``eval_process_bench``: the official R2R evaluation as a plain networkx script.

A standalone reimplementation of what Matterport3DSimulator's ``tasks/R2R/eval.py``
(``Evaluation``) and ``tasks/R2R/utils.py`` (``load_nav_graphs``) do, without the simulator
imports: read the episode file, build a networkx graph per scan from its connectivity JSON,
``nx.all_pairs_dijkstra_path_length`` per scan, then score every result item by item (NE,
oracle error, steps, TL, SR, OSR, SPL) and print the means. It imports only numpy and
networkx, as the official script's evaluation part does. Run as a whole process::

    python benchmarks/r2r_eval_networkx.py EPISODES.json CONNECTIVITY_DIR RESULTS.json

``eval_bench.py`` imports :func:`load_nav_graphs` and :class:`Evaluation` from here for its
in-process comparison (with ``fidelity=True`` it adds nDTW/SDTW, Ilharco et al.'s ``dtw.py``
recurrence, and CLS, Jain et al.'s ``cls.py``).
"""

from __future__ import annotations

import json
import sys
from collections import defaultdict
from itertools import pairwise

import networkx as nx
import numpy as np

ERROR_MARGIN = 3.0


def load_nav_graphs(scans, connectivity_dir: str) -> dict:
    """One undirected networkx graph per scan, edge weight = Euclidean distance of the poses."""

    def distance(pose1, pose2):
        return ((pose1["pose"][3] - pose2["pose"][3]) ** 2 + (pose1["pose"][7] - pose2["pose"][7]) ** 2
                + (pose1["pose"][11] - pose2["pose"][11]) ** 2) ** 0.5

    graphs = {}
    for scan in scans:
        with open(f"{connectivity_dir}/{scan}_connectivity.json") as f:
            g = nx.Graph()
            positions = {}
            data = json.load(f)
            for i, item in enumerate(data):
                if item["included"]:
                    for j, conn in enumerate(item["unobstructed"]):
                        if conn and data[j]["included"]:
                            positions[item["image_id"]] = np.array([item["pose"][3], item["pose"][7], item["pose"][11]])
                            g.add_edge(item["image_id"], data[j]["image_id"], weight=distance(item, data[j]))
            nx.set_node_attributes(g, values=positions, name="position")
            graphs[scan] = g
    return graphs


class Evaluation:
    """``eval.py``'s ``Evaluation``: ground truth, graphs and all-pairs distances, then ``score``."""

    def __init__(self, items: list, graphs: dict, *, fidelity: bool = False) -> None:
        self.gt = {item["path_id"]: item for item in items}
        self.instr_ids = {f"{item['path_id']}_{k}" for item in items for k in range(len(item["instructions"]))}
        self.graphs = graphs
        self.distances = {scan: dict(nx.all_pairs_dijkstra_path_length(g)) for scan, g in graphs.items()}
        self.fidelity = fidelity

    def _get_nearest(self, scan, goal_id, path):
        near_id = path[0][0]
        near_d = self.distances[scan][near_id][goal_id]
        for item in path:
            d = self.distances[scan][item[0]][goal_id]
            if d < near_d:
                near_id, near_d = item[0], d
        return near_id

    def _score_item(self, instr_id: str, path: list) -> None:
        gt = self.gt[int(instr_id.split("_")[0])]
        scan = gt["scan"]
        dist = self.distances[scan]
        start, goal = gt["path"][0], gt["path"][-1]
        assert start == path[0][0], "Result trajectories should include the start position"
        final = path[-1][0]
        nearest = self._get_nearest(scan, goal, path)
        self.scores["nav_errors"].append(dist[final][goal])
        self.scores["oracle_errors"].append(dist[nearest][goal])
        self.scores["trajectory_steps"].append(len(path) - 1)
        length = 0.0
        prev = path[0]
        for curr in path[1:]:
            if prev[0] != curr[0]:
                self.graphs[scan][prev[0]][curr[0]]  # KeyError on a jump, as eval.py
            length += dist[prev[0]][curr[0]]
            prev = curr
        self.scores["trajectory_lengths"].append(length)
        self.scores["shortest_path_lengths"].append(dist[start][goal])
        if self.fidelity:
            pred = [p[0] for p in path]
            ref = gt["path"]
            table = np.inf * np.ones((len(pred) + 1, len(ref) + 1))
            table[0][0] = 0
            for i in range(1, len(pred) + 1):
                for j in range(1, len(ref) + 1):
                    best = min(table[i - 1][j], table[i][j - 1], table[i - 1][j - 1])
                    table[i][j] = dist[pred[i - 1]][ref[j - 1]] + best
            ndtw = np.exp(-table[len(pred)][len(ref)] / (ERROR_MARGIN * len(ref)))
            self.scores["ndtw"].append(ndtw)
            self.scores["sdtw"].append(ndtw * (dist[final][goal] <= ERROR_MARGIN))
            coverage = np.mean([np.exp(-np.min([dist[u][v] for v in pred]) / ERROR_MARGIN) for u in ref])
            ref_len = np.sum([dist[a][b] for a, b in pairwise(ref)])
            expected = coverage * ref_len
            self.scores["cls"].append(coverage * expected / (expected + np.abs(expected - length)))

    def score(self, results: list) -> dict:
        """Score the parsed results; the means as ``eval.py`` reports them (plus fidelity ones)."""
        self.scores = defaultdict(list)
        instr_ids = set(self.instr_ids)
        for item in results:
            if item["instr_id"] in instr_ids:
                instr_ids.remove(item["instr_id"])
                self._score_item(item["instr_id"], item["trajectory"])
        assert not instr_ids, f"missing {len(instr_ids)} instr_ids"
        s = self.scores
        spls = []
        for err, length, sp in zip(s["nav_errors"], s["trajectory_lengths"], s["shortest_path_lengths"]):
            if err < ERROR_MARGIN:
                spls.append(sp / max(length, sp) if sp > 0 else (1.0 if length == 0 else 0.0))
            else:
                spls.append(0.0)
        summary = {
            "TL": float(np.average(s["trajectory_lengths"])),
            "steps": float(np.average(s["trajectory_steps"])),
            "NE": float(np.average(s["nav_errors"])),
            "OSR": float(np.mean([e < ERROR_MARGIN for e in s["oracle_errors"]])),
            "SR": float(np.mean([e < ERROR_MARGIN for e in s["nav_errors"]])),
            "SPL": float(np.average(spls)),
        }
        if self.fidelity:
            summary |= {"nDTW": float(np.mean(s["ndtw"])), "SDTW": float(np.mean(s["sdtw"])), "CLS": float(np.mean(s["cls"]))}
        return summary


def main(argv: list[str]) -> int:
    episodes_path, connectivity_dir, results_path = argv
    with open(episodes_path) as f:
        items = json.load(f)
    graphs = load_nav_graphs(sorted({item["scan"] for item in items}), connectivity_dir)
    evaluation = Evaluation(items, graphs)
    with open(results_path) as f:
        summary = evaluation.score(json.load(f))
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
