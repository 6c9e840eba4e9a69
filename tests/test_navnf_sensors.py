"""NAV-NF sensors: the agents' detector's error model, its separation from the verifier's, the
room recogniser and FREE."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from lingonav.language.verifier import DetectorConfig, ObjectDetector, Verifier
from lingonav.tasks.navnf_sensors import (
    SIMILAR_CATEGORIES,
    AgentDetector,
    AgentDetectorConfig,
    RoomRecognizer,
    RoomRecognizerConfig,
    category_of,
    free_space,
    measure_detector,
    node_room_types,
    renderable,
    scene_views,
    verifier_detections,
)
from lingonav.world.house import generate_house
from lingonav.world.priors import OBJECTS

pytest.importorskip("torch")


@pytest.fixture(scope="module")
def house():
    return generate_house(3, rooms=(5, 8))


def _exact(**kw) -> AgentDetectorConfig:
    """The agents' detector with every random error switched off, then ``kw``."""
    base = dict(miss_rate=0.0, miss_per_metre=0.0, score_noise=0.0, depth_noise=0.0, bearing_noise=0.0,
                confusion_within=0.0, confusion_across=0.0)  # fmt: skip
    return AgentDetectorConfig(**(base | kw))


def _names_in(cat: str) -> set[str]:
    return {n for n, o in OBJECTS.items() if o.category == cat}


def test_defaults_differ_from_the_verifier():
    assert AgentDetectorConfig().threshold == 0.75
    assert Verifier().config == DetectorConfig() and DetectorConfig().threshold == 0.7
    with pytest.raises(Exception, match="confusion"):
        AgentDetectorConfig(confusion_within=0.7, confusion_across=0.5)


def test_within_category_confusion_happens_at_its_rate(house):
    """With only within-category confusions (rate 0.3), 30% of the detections of objects whose
    category has another name carry another name of that category, and no other name."""
    det = AgentDetector(_exact(confusion_within=0.3))
    swapped = total = 0
    for node in range(0, len(house.navgraph), 3):
        for key in range(25):
            d = det.detect(house, node, f"episode_{key}")
            for name, obj in zip(d.names, d.true_object):
                true = house.objects[obj].name
                cat = category_of(true)
                if len(_names_in(cat)) < 2:
                    assert name == true  # nothing to confuse it with
                    continue
                total += 1
                if name != true:
                    swapped += 1
                    assert category_of(name) == cat
    assert total > 500
    rate = swapped / total
    assert abs(rate - 0.3) < 4 * math.sqrt(0.3 * 0.7 / total), rate


def test_cross_category_confusion_picks_similar_categories(house):
    similar = dict(SIMILAR_CATEGORIES)
    det = AgentDetector(_exact(confusion_across=0.5))
    swapped = total = 0
    for node in range(0, len(house.navgraph), 3):
        for key in range(20):
            d = det.detect(house, node, f"episode_{key}")
            for name, obj in zip(d.names, d.true_object):
                cat = category_of(house.objects[obj].name)
                targets = {n for c in similar.get(cat, ()) for n in _names_in(c)}
                if not targets:
                    continue
                total += 1
                if name != house.objects[obj].name:
                    swapped += 1
                    assert name in targets, (cat, name)
    rate = swapped / total
    assert total > 300 and abs(rate - 0.5) < 4 * math.sqrt(0.25 / total), rate


def test_misses_grow_with_distance_and_scores_are_noisy(house):
    clean = AgentDetector(_exact())
    lossy = AgentDetector(_exact(miss_per_metre=0.3))
    near = [0, 0]
    far = [0, 0]
    for node in range(0, len(house.navgraph), 2):
        ref = clean.detect(house, node, "k")
        for key in range(10):
            got = set(lossy.detect(house, node, f"k{key}").true_object.tolist())
            for obj, depth in zip(ref.true_object, ref.depths):
                bucket = near if depth < 1.5 else far if depth > 2.5 else None
                if bucket is not None:
                    bucket[0] += int(obj not in got)
                    bucket[1] += 1
    assert near[1] > 50 and far[1] > 50
    assert far[0] / far[1] > near[0] / near[1] + 0.2
    noisy = AgentDetector(_exact(score_noise=0.1))
    a, b = noisy.detect(house, 5, "one"), noisy.detect(house, 5, "two")
    assert not np.array_equal(a.scores[: min(len(a), len(b))], b.scores[: min(len(a), len(b))])
    assert noisy.detect(house, 5, "one").names == a.names  # seeded per episode and viewpoint


def test_the_verifiers_detector_is_unaffected(house):
    det = ObjectDetector(house)
    before = [dict(det.scores(i)) for i in range(len(house.navgraph))]
    scene_views(house)
    for key in ("a", "b"):
        for i in range(len(house.navgraph)):
            AgentDetector().detect(house, i, key)
    again = ObjectDetector(house)
    assert [dict(again.scores(i)) for i in range(len(house.navgraph))] == before
    for i in range(len(house.navgraph)):
        assert set(verifier_detections(house, i).names) == again.detected_names(i)
    m = measure_detector([house])
    assert m["same_as_verifier"] is False and m["threshold"] == 0.75
    assert m["verifier"]["false_discovery_rate"] == 0.0 and m["verifier"]["false_positive_rate"] == 0.0
    assert m["false_discovery_rate"] > 0.0 and 0.0 < m["false_positive_rate"] < 0.05
    assert m["false_negative_rate"] > m["verifier"]["false_negative_rate"]


def test_room_recognizer_is_learned_and_imperfect():
    train = [generate_house(k, rooms=(5, 7)) for k in (21, 22, 23)]
    test = generate_house(24, rooms=(5, 7))
    rec = RoomRecognizer.train(train, RoomRecognizerConfig(epochs=8))
    node_p, edge_p = rec.probabilities(test)
    assert node_p.shape == (len(test.navgraph), 29) and np.allclose(node_p.sum(axis=1), 1.0, atol=1e-4)
    assert edge_p.shape[0] == len(test.navgraph.edge_list())
    acc = rec.accuracy([test])
    assert 0.2 < acc["viewpoint_accuracy"] < 1.0  # better than chance (1/29), not the ground truth
    truth = node_room_types(test)
    assert (node_p.argmax(axis=1) != truth).any()


def test_free_space_stops_at_walls_from_depth_alone(house):
    room = house.rooms[0]
    y1 = room.bbox[3]
    cx, cy = room.center
    f = free_space(house, np.array([[cx, cy]]), np.array([0.0]))[0]  # facing north
    assert 0.0 < f <= (y1 - cy) + 0.3
    v = scene_views(house)
    assert len(v.free) == len(house.navgraph.edge_list()) and (v.free >= 0).all() and (v.free <= 15.0).all()


def test_a_scene_without_geometry_reports_nothing(house):
    flat = dataclasses.replace(house, occupancy=np.zeros((0, 0), np.uint8), room_ids=np.zeros((0, 0), np.int16), cache={})
    assert not renderable(flat) and renderable(house)
    assert len(AgentDetector().detect(flat, 0, "k")) == 0 and len(verifier_detections(flat, 0)) == 0
