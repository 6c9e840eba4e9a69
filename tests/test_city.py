"""Procedural cities: determinism, connectivity, layout properties, serialisation, views."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from lingonav.errors import OptionError
from lingonav.world.city import CITY_STYLES, SPLITS, CityRegion, CityStyle, generate_city, generate_region

SMALL = CityStyle("tiny", block_x=90.0, block_y=80.0, jitter=8.0, diagonals=1, courts=2, size=400.0)


@pytest.fixture(scope="module")
def region() -> CityRegion:
    return generate_region(CITY_STYLES["oakvale"], seed=3, index=0)


def test_same_seed_same_region_different_seed_differs() -> None:
    a = generate_region(SMALL, 5, 0).to_dict()
    b = generate_region(SMALL, 5, 0).to_dict()
    c = generate_region(SMALL, 6, 0).to_dict()
    d = generate_region(SMALL, 5, 1).to_dict()
    assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)
    assert a["navgraph"]["positions"] != c["navgraph"]["positions"]
    assert a["navgraph"]["positions"] != d["navgraph"]["positions"]


@pytest.mark.parametrize("name", sorted(CITY_STYLES))
def test_every_style_is_strongly_connected_and_street_like(name: str) -> None:
    r = generate_region(CITY_STYLES[name], seed=1, index=2)
    g = r.graph
    assert r.scene.kind == "city"
    assert g.is_connected()  # strongly connected, one-way streets included
    w = g.edge_weights()
    assert w.max() <= CITY_STYLES[name].node_spacing + 1e-6
    assert w.min() > 10.0  # instructions round distances to 10 m: nodes must be farther apart
    x0, y0, x1, y1 = g.positions[:, 0].min(), g.positions[:, 1].min(), g.positions[:, 0].max(), g.positions[:, 1].max()
    assert 900 <= x1 - x0 <= 1100 and 900 <= y1 - y0 <= 1100  # about 1 km x 1 km
    # Every edge has a street name; intersections offer at least 3 directions.
    for i, j in g.edge_list().tolist():
        assert r.street(i, j)
    degree = np.diff(g.adjacency.indptr)
    assert (degree >= 3).sum() >= 20
    kinds = {b.kind for b in r.buildings}
    assert {"shop", "house", "park"} <= kinds
    assert all(b.sign == b.name.upper() for b in r.buildings if b.kind == "shop")


def test_not_a_perfect_lattice(region: CityRegion) -> None:
    g = region.graph
    e = g.edge_list()
    d = g.positions[e[:, 1], :2] - g.positions[e[:, 0], :2]
    angle = np.degrees(np.arctan2(d[:, 0], d[:, 1])) % 90.0
    off_axis = np.minimum(angle, 90.0 - angle)
    assert (off_axis > 1.0).mean() > 0.5  # jittered intersections bend the streets
    assert (off_axis > 30.0).any()  # diagonal avenues
    und = ((g.adjacency + g.adjacency.T) > 0).sum(axis=1).A1
    assert (und == 1).any()  # dead ends (courts, removed segments at the edge)
    assert any(s.endswith(" Ct") for s in region.edge_streets.values())


def test_one_way_streets_are_optional_and_keep_connectivity() -> None:
    two_way = generate_region(replace(SMALL, one_way_fraction=0.0), 2, 0).graph
    one_way = generate_region(replace(SMALL, one_way_fraction=1.0), 2, 0).graph
    adj = one_way.adjacency
    asym = (adj > 0).astype(int) - (adj.T > 0).astype(int)
    assert abs(asym).sum() > 0
    assert ((two_way.adjacency > 0) != (two_way.adjacency.T > 0)).nnz == 0
    assert one_way.is_connected()


def test_city_splits_and_roundtrip() -> None:
    city = generate_city(0, replace(SMALL, name="rt"), n_regions=10)
    assert [r.split for r in city.regions] == list(SPLITS)
    assert len(city.split("train")) == 7 and len(city.split("dev")) == 1 and len(city.split("test")) == 2
    r = city.regions[8]
    back = CityRegion.from_dict(json.loads(json.dumps(r.to_dict())))
    assert back.id == r.id and back.split == "test"
    assert np.array_equal(back.scene.occupancy, r.scene.occupancy)
    assert np.allclose(back.graph.positions, r.graph.positions)
    assert back.edge_streets == r.edge_streets
    assert [o.position for o in back.scene.objects] == [o.position for o in r.scene.objects]


def test_bad_options() -> None:
    with pytest.raises(OptionError, match="style"):
        generate_city(0, "atlantis")
    with pytest.raises(OptionError, match="jitter"):
        CityStyle("x", jitter=100.0)
    with pytest.raises(OptionError, match="street_names"):
        CityStyle("x", street_names="klingon")


def test_views_show_facades_and_read_signs() -> None:
    from lingonav.tasks.street import N_VIEWS, ViewConfig, ocr_vector, view_features

    r = generate_region(replace(SMALL, shop_fraction=1.0, park_fraction=0.0, landmark_fraction=0.0), 4, 0)
    cfg = ViewConfig()
    f = view_features(r, cfg)
    n = len(r.graph)
    assert f.cnn.shape == (n, N_VIEWS, cfg.cnn_dim) and f.ocr.shape == (n, N_VIEWS, cfg.ocr_dim)
    assert view_features(r, cfg) is f  # cached per region
    signs = {b.sign for b in r.buildings if b.sign}
    read = [t for node in f.signs for view in node for t in view]
    assert read and set(read) <= signs
    # The OCR vector of a view is the hashed bag of words of exactly the signs read there.
    i, v = next((i, v) for i in range(n) for v in range(N_VIEWS) if f.signs[i][v])
    assert np.array_equal(f.ocr[i, v], ocr_vector(f.signs[i][v], cfg.ocr_dim))
    # Views differ by direction (facades on one side, open street on another).
    assert np.abs(f.cnn[:, 0] - f.cnn[:, 2]).mean() > 0.01
    # A sign is only read when the shop is near: every read sign's shop is within range.
    by_sign = {b.sign: b for b in r.buildings if b.sign}
    for view_text in f.signs[i][v]:
        b = by_sign[view_text]
        x0, y0, x1, y1 = b.footprint
        p = r.graph.positions[i, :2]
        d = math.hypot(max(x0 - p[0], 0, p[0] - x1), max(y0 - p[1], 0, p[1] - y1))
        assert d <= cfg.ocr_distance + 1.0
