"""City datasets: region files (save/load, exact round trip, errors naming file and field),
``lingonav dataset generate --task street`` (splits by region, determinism, resumption),
``Dataset`` loading regions, and the manifest and episode checks on them."""

from __future__ import annotations

import gzip
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from lingonav.cli import main
from lingonav.datasets.generate import SPLITS, Dataset, DatasetSpec, generate_dataset
from lingonav.datasets.validate import (
    check_dataset,
    check_episodes_in_scenes,
    check_manifest,
)
from lingonav.errors import FormatError, OptionError
from lingonav.tasks.episode import episode_from_dict
from lingonav.tasks.street import StreetEpisode, view_features
from lingonav.world.city import CityRegion, CityStyle, generate_region
from lingonav.world.city_io import load_region, region_from_dict, save_region

TINY = CityStyle("tiny", block_x=90.0, block_y=80.0, jitter=8.0, diagonals=1, courts=2, size=400.0, one_way_fraction=0.3)
SPEC = DatasetSpec.city(regions=4, episodes=5, seed=2, region_size=400.0)


def _tree_bytes(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file() and p.name != ".lingonav.lock"}


@pytest.fixture(scope="module")
def city_data(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("city")
    generate_dataset(SPEC, out)
    return out


# --- region files -----------------------------------------------------------------------------
def test_region_file_round_trips_exactly(tmp_path) -> None:
    r = generate_region(TINY, 3, 1)
    p = save_region(r, tmp_path / "a.json")
    back = load_region(p)
    assert isinstance(back, CityRegion)
    assert back.to_dict() == r.to_dict()
    assert (back.id, back.city, back.split, back.intersections) == (r.id, r.city, r.split, r.intersections)
    assert np.array_equal(back.scene.occupancy, r.scene.occupancy)
    assert back.scene.objects == r.scene.objects
    assert np.array_equal(back.graph.positions, r.graph.positions)
    assert (back.graph.adjacency != r.graph.adjacency).nnz == 0
    assert back.edge_streets == r.edge_streets and back.buildings == r.buildings
    # What an agent sees is rebuilt exactly: rendered views and sign reading.
    fa, fb = view_features(r), view_features(back)
    assert np.array_equal(fa.vectors, fb.vectors) and fa.signs == fb.signs
    # The same region gives the same bytes.
    assert save_region(back, tmp_path / "b.json").read_bytes() == p.read_bytes()
    assert save_region(r, tmp_path).name == f"{r.id}.json"  # a directory gets <id>.json


def _broken(tmp_path: Path, edit) -> Path:
    d = generate_region(TINY, 3, 1).to_dict()
    edit(d)
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(d))
    return p


@pytest.mark.parametrize(
    "edit, field, record",
    [
        (lambda d: d.update(format="lingonav.scene"), "format", None),
        (lambda d: d.update(version=7), "version", None),
        (lambda d: d.pop("navgraph"), "navgraph", None),
        (lambda d: d["navgraph"]["positions"][4].__setitem__(0, "x"), "navgraph.positions", 4),
        (lambda d: d.update(resolution=-2.0), "resolution", None),
        (lambda d: d.update(shape=[10]), "shape", None),
        (lambda d: d["edge_streets"].__setitem__(2, [0, 10**6, "Elm St"]), "edge_streets", 2),
        (lambda d: d["edge_streets"].pop(0), "edge_streets", None),  # an edge without a street name
        (lambda d: d["buildings"][1].update(kind="castle"), "buildings[1].kind", 1),
        (lambda d: d["buildings"][0].update(footprint=[5, 5, 1, 9]), "buildings[0].footprint", 0),
        (lambda d: d["buildings"][0].update(color=[0, 0, 999]), "buildings[0].color", 0),
        (lambda d: d.update(intersections=[0, -3]), "intersections", 1),
        (lambda d: d.update(city=""), "city", None),
    ],
)
def test_bad_region_files_name_the_file_and_field(tmp_path, edit, field, record) -> None:
    p = _broken(tmp_path, edit)
    with pytest.raises(FormatError) as e:
        load_region(p)
    assert e.value.path == str(p) and e.value.field == field and e.value.record == record, str(e.value)


def test_unreadable_region_files(tmp_path) -> None:
    with pytest.raises(FormatError, match="not found"):
        load_region(tmp_path / "none.json")
    p = tmp_path / "cut.json"
    p.write_text(json.dumps(generate_region(TINY, 3, 1).to_dict())[:500])
    with pytest.raises(FormatError, match="truncated JSON") as e:
        load_region(p)
    assert e.value.path == str(p)
    with pytest.raises(FormatError, match="city region"):
        region_from_dict([1, 2, 3], "x.json")


# --- generation -------------------------------------------------------------------------------
def test_city_dataset_is_split_by_region_and_deterministic(city_data, tmp_path) -> None:
    ds = Dataset(city_data)
    m = ds.manifest
    assert ds.world == "city" and m["world"] == "city" and m["tasks"] == ["street"]
    assert (m["regions"], m["episodes_per_region"]) == (4, 5)
    assert m["city_options"] == {"city": "gridport", "region_size": 400.0, "instructions": "google"}
    train, unseen, test = (set(m["scenes"][s]) for s in ("train", "val_unseen", "test"))
    assert train and unseen and test and not (train & unseen) and not (train & test) and not (unseen & test)
    assert set(m["scenes"]["val_seen"]) == train
    assert len(train | unseen | test) == 4
    ids: set[str] = set()
    for split in SPLITS:
        eps = ds.episodes("street", split)
        assert eps and all(isinstance(e, StreetEpisode) and e.split == split for e in eps)
        assert {e.scene_id for e in eps} <= set(m["scenes"][split])
        assert m["episodes"]["street"][split] == len(eps)
        assert all(e.instruction and e.path and e.city == "gridport" for e in eps)
        ids |= {e.episode_id for e in eps}
    assert len(ids) == sum(m["episodes"]["street"].values())  # unique across splits
    assert len(ds.episodes("street", "train")) == 5 * len(train) and len(ds.episodes("street", "val_seen")) == len(train)
    # The same spec gives the same bytes; another seed other regions.
    again = tmp_path / "again"
    generate_dataset(SPEC, again)
    assert _tree_bytes(city_data) == _tree_bytes(again)
    other = tmp_path / "other"
    generate_dataset(DatasetSpec.city(regions=4, episodes=5, seed=3, region_size=400.0), other)
    a, b = (Path(d) / "scenes" / "gridport_r0.json" for d in (city_data, other))
    assert a.read_bytes() != b.read_bytes()


def test_dataset_loads_regions_and_checks_episodes_against_them(city_data) -> None:
    ds = Dataset(city_data)
    eps = ds.episodes("street", "val_unseen")
    scenes = ds.scenes_for(eps)
    assert set(scenes) == {e.scene_id for e in eps}
    region = next(iter(scenes.values()))
    assert isinstance(region, CityRegion) and region.split == "val_unseen"
    assert ds.scene(region.id) is region  # cached
    check_episodes_in_scenes(eps, scenes, path="val_unseen.jsonl.gz")
    summary = check_dataset(city_data)
    assert summary["scenes checked"] == 4 and summary["street test"] == len(ds.episodes("street", "test"))

    def bad(**change) -> FormatError:
        ep = episode_from_dict({**eps[0].to_dict(), **change})
        with pytest.raises(FormatError) as e:
            check_episodes_in_scenes([eps[1], ep], scenes, path="f.jsonl")
        assert e.value.path == "f.jsonl" and e.value.record == 1
        return e.value

    assert bad(start_node="nowhere").field == "start_node"
    assert bad(path=[eps[0].path[0], "nowhere"]).field == "path[1]"
    assert bad(path=[eps[0].path[0], eps[0].path[-1]]).field == "path[1]"  # not an edge
    assert bad(city="oakvale").field == "city"
    assert bad(scene_id="gridport_r9").field == "scene_id"


def test_region_file_that_is_another_region_is_refused(city_data, tmp_path) -> None:
    copy = tmp_path / "copy"
    shutil.copytree(city_data, copy)
    r0 = copy / "scenes" / "gridport_r0.json"
    r1 = copy / "scenes" / "gridport_r1.json"
    r1.write_bytes(r0.read_bytes())
    with pytest.raises(FormatError, match="gridport_r0") as e:
        Dataset(copy).scene("gridport_r1")
    assert e.value.path == str(r1) and e.value.field == "id"


def test_interrupted_generation_finishes_the_missing_regions(city_data, tmp_path) -> None:
    copy = tmp_path / "copy"
    shutil.copytree(city_data, copy)
    want = _tree_bytes(copy)
    (copy / "shards" / "gridport_r2.json").unlink()  # that region was in flight when the run died
    (copy / "scenes" / "gridport_r2.json").write_text("{")
    shutil.rmtree(copy / "street")
    notes: list[str] = []
    generate_dataset(SPEC, copy, notice=notes.append)
    assert any("3 of 4 regions" in n for n in notes), notes
    assert _tree_bytes(copy) == want


def test_manifest_checks_know_the_world(city_data) -> None:
    m = json.loads((city_data / "dataset.json").read_text())
    check_manifest(m, "dataset.json")
    for change, field in (({"world": "moon"}, "world"), ({"world": "house"}, "tasks"), ({"regions": -1}, "regions"),
                          ({"city_options": [1]}, "city_options")):
        with pytest.raises(FormatError) as e:
            check_manifest({**m, **change}, "dataset.json")
        assert e.value.field == field and e.value.path == "dataset.json", str(e.value)
    leak = {**m, "scenes": {**m["scenes"], "test": m["scenes"]["test"] + m["scenes"]["train"][:1]}}
    with pytest.raises(FormatError, match="leakage"):
        check_manifest(leak, "dataset.json")


def test_episode_files_of_city_datasets_are_gzipped_json_lines(city_data) -> None:
    with gzip.open(city_data / "street" / "test.jsonl.gz", "rt") as f:
        rows = [json.loads(line) for line in f]
    assert rows and all(r["task"] == "street" and r["split"] == "test" for r in rows)


# --- options ------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "spec, option",
    [
        (DatasetSpec(tasks=("street", "pointnav"), houses=3, episodes=1), "--task"),
        (DatasetSpec.city(regions=2, episodes=1), "--regions"),
        (DatasetSpec.city(regions=3, episodes=1, region_size=100.0), "--region-size"),
        (DatasetSpec.city(regions=3, episodes=1, city="atlantis"), "--city"),
        (DatasetSpec.city(regions=3, episodes=1, instructions="haiku"), "--instructions"),
        (DatasetSpec(tasks=("pointnav",), houses=3, episodes=1, city_options={"city": "gridport"}), "--city"),
        (DatasetSpec(tasks=("street",), houses=3, episodes=1, city_options={"colour": "red"}), "city_options"),
    ],
)
def test_bad_city_specs_name_the_option(spec, option) -> None:
    with pytest.raises(OptionError) as e:
        spec.validate()
    assert e.value.option == option, str(e.value)


def test_cli_generates_street_and_refuses_options_of_the_other_world(tmp_path, capsys) -> None:
    out = tmp_path / "d"
    args = ["dataset", "generate", "--task", "street", "--regions", "3", "--episodes", "2", "--region-size", "400",
            "--city", "oakvale", "--instructions", "classic", "--seed", "5", "--backend", "inprocess", "--out", str(out)]
    assert main(args) == 0
    m = Dataset(out).manifest
    assert m["city_options"] == {"city": "oakvale", "region_size": 400.0, "instructions": "classic"} and m["seed"] == 5
    assert set(m["scenes"]["test"]) <= {"oakvale_r0", "oakvale_r1", "oakvale_r2"}
    capsys.readouterr()
    assert main(["dataset", "generate", "--task", "street", "--houses", "3", "--out", str(tmp_path / "e")]) == 2
    assert "--houses is for house tasks" in capsys.readouterr().err
    assert main(["dataset", "generate", "--task", "pointnav", "--regions", "3", "--out", str(tmp_path / "f")]) == 2
    assert "--regions is for city tasks" in capsys.readouterr().err
    assert main(["dataset", "generate", "--task", "street,vln", "--out", str(tmp_path / "g")]) == 2
    assert "one world" in capsys.readouterr().err
    assert main(["dataset", "generate", "--task", "street", "--region-size", "nan", "--out", str(tmp_path / "h")]) == 2
    assert "--region-size" in capsys.readouterr().err
