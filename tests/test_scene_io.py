"""Tests of saving and loading Scenes: lossless round trips and errors that name the file."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from lingonav.errors import FormatError
from lingonav.world.house import generate_house
from lingonav.world.io import load_scene, save_scene
from lingonav.world.scene import Scene


@pytest.fixture(scope="module")
def scene() -> Scene:
    return generate_house(42, rooms=9)


@pytest.fixture()
def saved(scene, tmp_path) -> Path:
    return save_scene(scene, tmp_path / "house.json")


def test_round_trip_is_lossless(scene, saved):
    back = load_scene(saved)
    for attr in ("id", "kind", "resolution", "origin", "wall_height", "rooms", "doors", "objects", "meta"):
        assert getattr(back, attr) == getattr(scene, attr), attr
    for grid in ("occupancy", "room_ids"):
        a, b = getattr(scene, grid), getattr(back, grid)
        assert a.dtype == b.dtype and np.array_equal(a, b)
    g, h = scene.navgraph, back.navgraph
    assert g is not None and h is not None
    assert h.node_ids == g.node_ids and h.meta == g.meta
    assert np.array_equal(h.positions, g.positions) and np.array_equal(h.node_rooms, g.node_rooms)
    assert np.array_equal(h.edge_list(), g.edge_list()) and np.array_equal(h.edge_weights(), g.edge_weights())
    assert np.array_equal(h.distances, g.distances)
    # Saving what was loaded gives the same bytes.
    again = save_scene(back, saved.parent / "again" / "house.json")
    text = saved.read_text().replace('"grids":"house.npz"', "")
    assert again.read_text().replace('"grids":"house.npz"', "") == text
    assert again.with_suffix(".npz").read_bytes() == saved.with_suffix(".npz").read_bytes()


def test_save_to_directory_uses_scene_id(scene, tmp_path):
    p = save_scene(scene, tmp_path)
    assert p == tmp_path / f"{scene.id}.json" and p.with_suffix(".npz").exists()
    assert load_scene(p).id == scene.id


def test_truncated_json_names_the_file(saved):
    text = saved.read_text()
    saved.write_text(text[: len(text) // 3])
    with pytest.raises(FormatError) as err:
        load_scene(saved)
    assert err.value.path == str(saved) and "JSON" in str(err.value)


def test_binary_garbage_names_the_file(saved):
    saved.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(FormatError) as err:
        load_scene(saved)
    assert err.value.path == str(saved)


def test_missing_file(tmp_path):
    with pytest.raises(FormatError) as err:
        load_scene(tmp_path / "nope.json")
    assert "nope.json" in str(err.value)


@pytest.mark.parametrize("cut", [0.5, 0.05])
def test_truncated_npz_names_the_grid_file(saved, cut):
    npz = saved.with_suffix(".npz")
    data = npz.read_bytes()
    npz.write_bytes(data[: int(len(data) * cut)])
    with pytest.raises(FormatError) as err:
        load_scene(saved)
    assert err.value.path == str(npz)


def test_corrupt_npz_names_the_grid_file(saved):
    npz = saved.with_suffix(".npz")
    data = bytearray(npz.read_bytes())
    rng = np.random.default_rng(0)
    # Scramble the compressed payload in the middle (headers intact).
    mid = len(data) // 2
    data[mid : mid + 64] = rng.integers(0, 256, 64, dtype=np.uint8).tobytes()
    npz.write_bytes(bytes(data))
    with pytest.raises(FormatError) as err:
        load_scene(saved)
    assert err.value.path == str(npz)


def test_missing_npz(saved):
    saved.with_suffix(".npz").unlink()
    with pytest.raises(FormatError) as err:
        load_scene(saved)
    assert err.value.path == str(saved.with_suffix(".npz"))


def _edit(path: Path, fn) -> None:
    d = json.loads(path.read_text())
    fn(d)
    path.write_text(json.dumps(d))


def test_unknown_version_names_file_and_field(saved):
    _edit(saved, lambda d: d.update(version=99))
    with pytest.raises(FormatError) as err:
        load_scene(saved)
    assert (err.value.path, err.value.field) == (str(saved), "version") and "99" in str(err.value)


def test_wrong_format_name(saved):
    _edit(saved, lambda d: d.update(format="something.else"))
    with pytest.raises(FormatError) as err:
        load_scene(saved)
    assert err.value.field == "format"


@pytest.mark.parametrize("key", ["rooms", "doors", "objects", "grids", "shape", "resolution"])
def test_missing_field_is_named(saved, key):
    _edit(saved, lambda d: d.pop(key))
    with pytest.raises(FormatError) as err:
        load_scene(saved)
    assert err.value.path == str(saved) and err.value.field == key


def test_grid_shape_mismatch(saved):
    _edit(saved, lambda d: d.update(shape=[d["shape"][0] + 1, d["shape"][1]]))
    with pytest.raises(FormatError) as err:
        load_scene(saved)
    assert err.value.field == "shape"


def test_malformed_record(saved):
    _edit(saved, lambda d: d["objects"][0].pop("position"))
    with pytest.raises(FormatError) as err:
        load_scene(saved)
    assert err.value.path == str(saved) and "position" in str(err.value)
