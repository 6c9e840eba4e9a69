"""Bad input gets a clear error and nothing is lost (issue 23).

The first part is a table of the audit's categories, each a case: the command a new user
would type with one bad input, the exit status it must give (0 = a correct result; 2 = a
clean error of lingonav's types; 1 = an operating-system error) and a fragment the message
must hold. Then the rules behind them: errors survive pickling (worker errors reach the user
as in-process), the CLI never prints a traceback, ``--out`` is never mixed or written by two
runs, truncated logs are reported, the validation layer of the project's own formats, the
time bounds, the LLM client's failure kinds and early stop, and ``report --serve``.
"""

from __future__ import annotations

import gzip
import json
import os
import pickle
import shutil
import signal
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from collections.abc import Callable
from pathlib import Path

import pytest

from lingonav.cli import main
from lingonav.datasets.generate import DatasetSpec, generate_dataset
from lingonav.errors import (
    FormatError,
    LingonavError,
    OptionError,
    OutputError,
    RunAborted,
)
from lingonav.evaluation.evaluate_cli import run_evaluation

SPEC = DatasetSpec(tasks=("pointnav", "roomnav", "vln", "objectnav"), houses=3, episodes=2, seed=3, rooms=(4, 5))


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """A small dataset, one of its scenes, and a finished RoomNav run on it."""
    root = tmp_path_factory.mktemp("errors")
    data = root / "data"
    generate_dataset(SPEC, data)
    run = root / "run"
    run_evaluation(str(data), "roomnav", "random", "train", str(run), quiet=True)
    scene = sorted((data / "scenes").glob("*.json"))[0]
    return {"root": root, "data": data, "run": run, "scene": scene}


def cli(capsys, *argv: object) -> tuple[int, str, str]:
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def assert_clean(rc: int, err: str, code: int = 2, fragment: str | None = None) -> None:
    assert rc == code, f"exit {rc}, expected {code}: {err[-800:]}"
    assert "Traceback" not in err and "unexpected" not in err, err[-800:]
    if fragment is not None:
        assert fragment in err, f"{fragment!r} not in: {err[-800:]}"


# --- fixtures that break one thing ----------------------------------------------------------
def scene_with(world, tmp_path, edit: Callable[[dict], None]) -> Path:
    """A copy of the world's scene (JSON + grids) with ``edit`` applied to its JSON."""
    src = world["scene"]
    dst = tmp_path / src.name
    shutil.copy(src.with_suffix(".npz"), dst.with_suffix(".npz"))
    d = json.loads(src.read_text())
    edit(d)
    dst.write_text(json.dumps(d))  # json writes NaN / Infinity literals, as a careless writer would
    return dst


def dataset_with(world, tmp_path, task: str, split: str, edit: Callable[[list[dict]], None]) -> Path:
    """A copy of the world's dataset whose ``task/split`` episodes went through ``edit``."""
    dst = tmp_path / "data"
    shutil.copytree(world["data"], dst)
    f = dst / task / f"{split}.jsonl.gz"
    recs = [json.loads(line) for line in gzip.decompress(f.read_bytes()).decode().splitlines()]
    edit(recs)
    f.write_bytes(gzip.compress("".join(json.dumps(r) + "\n" for r in recs).encode()))
    return dst


def _set(key: str, value: object, k: int = 0) -> Callable[[list[dict]], None]:
    def edit(recs: list[dict]) -> None:
        recs[k][key] = value

    return edit


def _wall_start(world) -> tuple[float, float]:
    from lingonav.world.io import load_scene
    from lingonav.world.scene import WALL

    s = load_scene(world["scene"])
    import numpy as np

    r, c = np.argwhere(s.occupancy == WALL)[0]
    x, y = s.cell_to_world(r, c)
    return float(x), float(y)


# --- the audit's categories -------------------------------------------------------------------
SCENE_CASES = {
    "missing origin": (lambda d: d.pop("origin"), "field 'origin'"),
    "NaN origin": (lambda d: d.__setitem__("origin", [float("nan"), 0.0]), "field 'origin'"),
    "NaN resolution": (lambda d: d.__setitem__("resolution", float("nan")), "field 'resolution'"),
    "zero resolution": (lambda d: d.__setitem__("resolution", 0), "field 'resolution'"),
    "duplicated room id": (lambda d: d["rooms"][1].__setitem__("id", d["rooms"][0]["id"]), "duplicate room id"),
    "duplicated object id": (lambda d: d["objects"][1].__setitem__("id", d["objects"][0]["id"]), "duplicate object id"),
    "door to an unknown room": (lambda d: d["doors"][0].__setitem__("rooms", [0, 999]), "does not exist"),
    "object in an unknown room": (lambda d: d["objects"][0].__setitem__("room", 999), "does not exist"),
    "NaN node position": (lambda d: d["navgraph"]["positions"][0].__setitem__(0, float("nan")), "navgraph.positions"),
    "unknown room type": (lambda d: d["rooms"][0].__setitem__("type", "dungeon"), "unknown room type"),
    "huge object position": (lambda d: d["objects"][0].__setitem__("position", [1e30, 0.0, 0.5]), "position"),
    "object far outside": (lambda d: d["objects"][0].__setitem__("position", [5000.0, 0.0, 0.5]), "outside the scene"),
    "rooms not a list": (lambda d: d.__setitem__("rooms", "kitchen"), "field 'rooms'"),
    "id not a string": (lambda d: d.__setitem__("id", 7), "field 'id'"),
    "grids is a path": (lambda d: d.__setitem__("grids", "../../etc/passwd"), "field 'grids'"),
    "edge out of range": (lambda d: d["navgraph"]["edges"].append([0, 10**6]), "navgraph.edges"),
}


@pytest.mark.parametrize("case", sorted(SCENE_CASES))
def test_bad_scenes_are_clean_errors_naming_the_field(world, tmp_path, capsys, case):
    edit, fragment = SCENE_CASES[case]
    p = scene_with(world, tmp_path, edit)
    rc, _, err = cli(capsys, "world", "show", p, "--png", tmp_path / "x.png")
    assert_clean(rc, err, 2, fragment)
    assert str(p) in err
    assert not (tmp_path / "x.png").exists()


def test_sim_play_on_a_scene_without_origin(world, tmp_path, capsys):
    p = scene_with(world, tmp_path, lambda d: d.pop("origin"))
    rc, _, err = cli(capsys, "sim", "play", p, "--out", tmp_path / "w.gif")
    assert_clean(rc, err, 2, "field 'origin'")


EPISODE_CASES = {
    # (task, split, edit or a callable of the world giving one, fragment)
    "PointNav start inside a wall": ("pointnav", "train", lambda w: _set("start_position", list(_wall_start(w))), "not free space"),
    "NaN start": ("pointnav", "train", lambda w: _set("start_position", [float("nan"), 1.0]), "field 'start_position'"),
    "NaN heading": ("roomnav", "train", lambda w: _set("start_heading", float("nan")), "field 'start_heading'"),
    "goal at infinity": ("pointnav", "train", lambda w: _set("goal_position", [float("inf"), 0.0]), "field 'goal_position'"),
    "goal outside the scene": ("pointnav", "train", lambda w: _set("goal_position", [-500.0, 0.0]), "outside the scene"),
    "NaN geodesic distance": ("pointnav", "train", lambda w: _set("geodesic_distance", float("nan")), "geodesic_distance"),
    "negative distance": ("vln", "train", lambda w: _set("distance", -3.0), "field 'distance'"),
    "empty VLN path": ("vln", "train", lambda w: _set("path", []), "field 'path'"),
    "unknown start node": ("vln", "train", lambda w: _set("start_node", "nowhere"), "field 'start_node'"),
    "path not connected": ("vln", "train", lambda w: (lambda recs: recs[0].__setitem__("path", [recs[0]["path"][0], recs[0]["path"][-1]])),
                           "not connected"),
    "unknown viewpoint in path": ("vln", "train", lambda w: (lambda recs: recs[0]["path"].append("nowhere")), "path["),
    "duplicated episode id": ("roomnav", "train", lambda w: (lambda recs: recs[1].__setitem__("episode_id", recs[0]["episode_id"])),
                              "duplicate episode_id"),
    "unknown target room type": ("roomnav", "train", lambda w: _set("target_room_type", "dungeon"), "target_room_type"),
    "unknown target room": ("roomnav", "train", lambda w: _set("target_rooms", [999]), "field 'target_rooms'"),
    "unknown target object": ("objectnav", "train", lambda w: _set("target_object", 9999), "field 'target_object'"),
    "episode of another split's house": ("roomnav", "train", lambda w: _set("scene_id", json.loads(
        (w["data"] / "dataset.json").read_text())["scenes"]["test"][0]), "leakage"),
    "unknown scene": ("roomnav", "train", lambda w: _set("scene_id", "house_999999"), "scene_id"),
    "empty episode id": ("roomnav", "train", lambda w: _set("episode_id", ""), "field 'episode_id'"),
}


@pytest.mark.parametrize("case", sorted(EPISODE_CASES))
def test_bad_episodes_are_clean_errors_before_any_episode_runs(world, tmp_path, capsys, case):
    task, split, make_edit, fragment = EPISODE_CASES[case]
    data = dataset_with(world, tmp_path, task, split, make_edit(world))
    out = tmp_path / "run"
    rc, _, err = cli(capsys, "evaluate", "--data", data, "--task", task, "--split", split, "--out", out)
    assert_clean(rc, err, 2, fragment)
    assert not (out / "trajectories.jsonl").exists() and not (out / "metrics.json").exists()


@pytest.mark.parametrize("argv, fragment", [
    (["dataset", "generate", "--rooms", "0"], "--rooms"),
    (["dataset", "generate", "--rooms", "1"], "--rooms"),
    (["dataset", "generate", "--rooms", "2"], "--rooms"),
    (["dataset", "generate", "--rooms", "33"], "--rooms"),
    (["dataset", "generate", "--rooms", "1000"], "--rooms"),
    (["dataset", "generate", "--rooms", "8-5"], "--rooms"),
    (["dataset", "generate", "--rooms", "x"], "--rooms"),
    (["dataset", "generate", "--seed", "-1"], "--seed"),
    (["dataset", "generate", "--houses", "0"], "--houses"),
    (["dataset", "generate", "--houses", "2"], "--houses"),
    (["dataset", "generate", "--houses", "10000000"], "--houses"),
    (["dataset", "generate", "--episodes", "-1"], "--episodes"),
    (["dataset", "generate", "--episodes", "1.5"], "--episodes"),
    (["dataset", "generate", "--workers", "0"], "--workers"),
    (["dataset", "generate", "--task", "teleport"], "--task"),
    (["dataset", "generate", "--task", "pointnav,pointnav"], "--task"),
    (["dataset", "generate", "--task", ","], "--task"),
    (["evaluate", "--task", "roomnav", "--batch-size", "-1"], "--batch-size"),
    (["evaluate", "--task", "roomnav", "--batch-size", "0"], "--batch-size"),
    (["evaluate", "--task", "roomnav", "--limit", "-1"], "--limit"),
    (["evaluate", "--task", "roomnav", "--limit", "0"], "--limit"),
    (["evaluate", "--task", "roomnav", "--seed", "-1"], "--seed"),
    (["evaluate", "--task", "roomnav", "--split", "holdout"], "--split"),
    (["evaluate", "--task", "roomnav", "--agent", "oracle"], "--agent"),
    (["world", "generate", "--count", "0"], "--count"),
    (["world", "generate", "--seed", "-1"], "--seed"),
    (["world", "generate", "--rooms", "40"], "--rooms"),
    (["sim", "play", "SCENE", "--fps", "0"], "--fps"),
    (["sim", "play", "SCENE", "--size", "0"], "--size"),
    (["sim", "play", "SCENE", "--out", "walk.txt"], "--out"),
    (["report", "RUN", "--frames", "-1"], "--frames"),
    (["report", "RUN", "--page-size", "0"], "--page-size"),
    (["report", "RUN", "--port", "70000"], "--port"),
    (["report", "RUN", "--out", "report.txt"], "--out"),
    (["eval", "r2r", "--episodes", "E", "--connectivity", "C", "--results", "R", "--n-boot", str(10**9)], "--n-boot"),
    (["eval", "r2r", "--episodes", "E", "--connectivity", "C", "--results", "R", "--threshold", "nan"], "--threshold"),
    (["bench", "pointnav", "--resolution", "0"], "--resolution"),
    (["bench", "street", "--lr", "inf"], "--lr"),
    (["data", "reverie-navnf", "--episodes", "E", "--bboxes", "B", "--regions", "R", "--connectivity", "C", "--out", "O",
      "--landmark-rate", "2"], "--landmark-rate"),
])  # fmt: skip
def test_bad_arguments_are_argparse_errors(world, tmp_path, capsys, argv, fragment):
    subs = {"SCENE": str(world["scene"]), "RUN": str(world["run"])}
    argv = [subs.get(a, a) for a in argv]
    if argv[0] == "dataset":
        argv += ["--out", str(tmp_path / "d"), "--backend", "inprocess"]
    if argv[0] == "evaluate":
        argv += ["--data", str(world["data"]), "--out", str(tmp_path / "r")]
    rc, _, err = cli(capsys, *argv)
    assert_clean(rc, err, 2, fragment)
    assert "usage:" in err
    assert not (tmp_path / "d").exists() and not (tmp_path / "r").exists()


def test_out_that_is_a_file_or_under_a_file(world, tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    for out in (f, f / "sub"):
        rc, _, err = cli(capsys, "dataset", "generate", "--out", out, "--houses", "3")
        assert_clean(rc, err, 2, "--out")
        rc, _, err = cli(capsys, "evaluate", "--data", world["data"], "--task", "roomnav", "--out", out)
        assert_clean(rc, err, 2, "--out")
        rc, _, err = cli(capsys, "world", "generate", "--out", out)
        assert_clean(rc, err, 2, "--out")
    (tmp_path / "dir.png").mkdir()
    rc, _, err = cli(capsys, "world", "show", world["scene"], "--png", tmp_path / "dir.png")
    assert_clean(rc, err, 2, "is a directory")


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write anywhere")
def test_out_in_an_unwritable_directory(tmp_path, capsys):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        rc, _, err = cli(capsys, "dataset", "generate", "--out", ro / "d", "--houses", "3")
        assert_clean(rc, err, 2, "not writable")
    finally:
        ro.chmod(0o700)


def test_missing_inputs_name_the_path(world, tmp_path, capsys):
    rc, _, err = cli(capsys, "world", "show", tmp_path / "nope.json")
    assert_clean(rc, err, 2, "nope.json")
    rc, _, err = cli(capsys, "evaluate", "--data", tmp_path / "nodata", "--task", "roomnav")
    assert_clean(rc, err, 2, "nodata")
    rc, _, err = cli(capsys, "data", "check", world["data"] / "vln" / "train.jsonl.gz", "--connectivity", "/nonexistent")
    assert rc in (0, 2) and "Traceback" not in err
    rc, _, err = cli(capsys, "report", tmp_path / "norun")
    assert_clean(rc, err, 2, "norun")


def test_manifest_tasks_must_be_a_list(world, tmp_path, capsys):
    data = tmp_path / "data"
    shutil.copytree(world["data"], data)
    m = json.loads((data / "dataset.json").read_text())
    m["tasks"] = "pointnav"
    (data / "dataset.json").write_text(json.dumps(m))
    rc, _, err = cli(capsys, "evaluate", "--data", data, "--task", "pointnav", "--out", tmp_path / "r")
    assert_clean(rc, err, 2, "field 'tasks': expected a non-empty list of task names")


def test_manifest_listing_a_house_in_two_splits_is_leakage(world, tmp_path, capsys):
    data = tmp_path / "data"
    shutil.copytree(world["data"], data)
    m = json.loads((data / "dataset.json").read_text())
    m["scenes"]["test"].append(m["scenes"]["train"][0])
    (data / "dataset.json").write_text(json.dumps(m))
    rc, _, err = cli(capsys, "data", "check", data)
    assert_clean(rc, err, 2, "leakage")


# --- 6. errors survive pickling ----------------------------------------------------------------
def _error_types() -> list[type[BaseException]]:
    """Every LingonavError subclass defined in src/lingonav (found by reading the source, imported by module)."""
    import ast
    import importlib

    src = Path(__file__).resolve().parents[1] / "src" / "lingonav"
    found = []
    for f in sorted(src.rglob("*.py")):
        tree = ast.parse(f.read_text())
        names = [n.name for n in tree.body if isinstance(n, ast.ClassDef)
                 and any(getattr(b, "id", getattr(b, "attr", "")).endswith(("Error", "Unavailable", "Aborted")) for b in n.bases)]
        if names:
            mod = importlib.import_module(".".join(("lingonav", *f.relative_to(src).with_suffix("").parts)).removesuffix(".__init__"))
            found += [getattr(mod, n) for n in names if isinstance(getattr(mod, n), type)
                      and issubclass(getattr(mod, n), LingonavError)]
    return found


def _instance(cls: type[BaseException]) -> BaseException:
    if issubclass(cls, FormatError):
        return cls("bad", path="/x/y.json", record=3, field="f", hint="fix it")
    if issubclass(cls, OptionError):
        return cls("--rooms", "must be at least 3")
    if issubclass(cls, OutputError):
        return cls("/out", "busy", hint="wait")
    return cls("something went wrong")


def test_every_project_error_round_trips_through_pickle():
    types = _error_types()
    assert {FormatError, OptionError, OutputError, RunAborted} <= set(types) and len(types) >= 6
    for cls in types:
        e = _instance(cls)
        e.extra = {"k": 1}  # attributes set after construction travel too
        back = pickle.loads(pickle.dumps(e))
        assert type(back) is cls and str(back) == str(e) and back.args == e.args
        assert {k: v for k, v in vars(back).items()} == {k: v for k, v in vars(e).items()}, cls


def _bad_density_spec() -> DatasetSpec:
    return DatasetSpec(tasks=("pointnav",), houses=3, episodes=1, seed=0, rooms=(4, 5), house_options={"object_density": 99})


def test_worker_errors_reach_the_user_as_in_process(tmp_path):
    from lingonav.parallel import Executor

    msgs = []
    for name, ex in (("in", Executor("inprocess")), ("local", Executor("local", workers=2))):
        with pytest.raises(OptionError) as e:
            generate_dataset(_bad_density_spec(), tmp_path / name, executor=ex)
        msgs.append((e.value.option, e.value.message))
    assert msgs[0] == msgs[1] and msgs[0][0] == "object_density"


def test_dataset_generate_rooms_0_with_local_workers_is_clean(tmp_path, capsys):
    rc, _, err = cli(capsys, "dataset", "generate", "--rooms", "0", "--houses", "3", "--out", tmp_path / "d",
                     "--backend", "local", "--workers", "2")
    assert_clean(rc, err, 2, "--rooms")
    assert "BrokenProcessPool" not in err


# --- 3. the CLI maps every failure to one line ------------------------------------------------
def test_os_errors_interrupts_and_bugs_are_one_line(monkeypatch, world, tmp_path, capsys):
    import lingonav.world.cli as wcli

    def boom(exc: BaseException) -> Callable[..., int]:
        def f(_args: object) -> int:
            raise exc

        return f

    cases = [(PermissionError(13, "Permission denied", "/x/y"), 1, "Permission denied: /x/y"),
             (OSError(28, "No space left on device", "/data/shard"), 1, "No space left on device"),
             (KeyboardInterrupt(), 130, "interrupted"),
             (ValueError("a bug"), 70, "unexpected ValueError: a bug")]
    for exc, code, fragment in cases:
        monkeypatch.setattr(wcli, "_show", boom(exc))
        rc, _, err = cli(capsys, "world", "show", world["scene"])
        assert rc == code and fragment in err and "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    rc, _, err = cli(capsys, "world", "show", world["scene"], "--debug")
    assert rc == 70 and "Traceback" in err  # --debug (anywhere) shows the traceback
    rc, _, err = cli(capsys, "--debug", "world", "show", tmp_path / "no.json")
    assert rc == 2


# --- 5. --out is never mixed, never shared, resumable -----------------------------------------
def test_evaluate_into_a_run_of_another_agent_or_split_refuses_or_starts_clean(world, tmp_path, capsys):
    out = tmp_path / "r"
    base = ["evaluate", "--data", world["data"], "--task", "roomnav", "--split", "train", "--out", out]
    assert cli(capsys, *base, "--agent", "random")[0] == 0
    before = (out / "trajectories.jsonl").read_bytes()
    for extra, what in ((["--agent", "expert"], "agent: 'random' here, 'expert' asked"),
                        (["--agent", "random", "--split", "val_unseen"], "split"),
                        (["--agent", "random", "--seed", "1"], "seed")):
        args = [*base[:-4], "--out", out] if "--split" in extra else base  # base without its --split
        rc, _, err = cli(capsys, *args, *extra)
        assert_clean(rc, err, 2, what)
        assert (out / "trajectories.jsonl").read_bytes() == before
    rc, out_text, _ = cli(capsys, *base, "--agent", "expert", "--force")
    assert rc == 0 and "--force: removed" in out_text
    meta = json.loads((out / "metrics.json").read_text())["meta"]
    assert meta["agent"] == "expert" and meta["resumed_from"] == 0
    recs = [json.loads(x) for x in (out / "trajectories.jsonl").read_text().splitlines()]
    assert len({r["episode_id"] for r in recs}) == len(recs) == meta["episodes"]
    rc, out_text, _ = cli(capsys, *base, "--agent", "expert")
    assert rc == 0 and f"resumed: {len(recs)} episode(s) of expert" in out_text


def test_legacy_run_without_settings_resumes_only_the_same_run(world, tmp_path, capsys):
    out = tmp_path / "legacy"
    shutil.copytree(world["run"], out)
    (out / "settings.json").unlink()
    rc, _, err = cli(capsys, "evaluate", "--data", world["data"], "--task", "roomnav", "--split", "train", "--agent", "expert",
                     "--out", out)
    assert_clean(rc, err, 2, "agent")
    rc, text, _ = cli(capsys, "evaluate", "--data", world["data"], "--task", "roomnav", "--split", "train", "--out", out)
    assert rc == 0 and "resumed" in text and (out / "settings.json").exists()


def test_generate_into_a_dataset_of_other_settings_refuses(world, tmp_path, capsys):
    out = tmp_path / "d"
    args = ["dataset", "generate", "--out", out, "--episodes", "1", "--rooms", "4-5", "--backend", "inprocess"]
    assert cli(capsys, *args, "--houses", "3", "--task", "pointnav")[0] == 0
    manifest = (out / "dataset.json").read_bytes()
    rc, _, err = cli(capsys, *args, "--houses", "4", "--task", "pointnav")
    assert_clean(rc, err, 2, "houses: 3 here, 4 asked")
    rc, _, err = cli(capsys, *args, "--houses", "3", "--task", "pointnav,vln")
    assert_clean(rc, err, 2, "tasks")
    assert (out / "dataset.json").read_bytes() == manifest
    rc, text, _ = cli(capsys, *args, "--houses", "4", "--task", "pointnav,vln", "--force")
    assert rc == 0 and "--force: removed" in text
    m = json.loads((out / "dataset.json").read_text())
    assert m["houses"] == 4 and m["tasks"] == ["pointnav", "vln"]
    assert sorted(p.stem for p in (out / "shards").glob("*.json")) == sorted({s for ids in m["scenes"].values() for s in ids})
    assert cli(capsys, "data", "check", out)[0] == 0  # no house both train and test, counts match


def test_a_second_run_into_a_locked_out_fails_at_once(world, tmp_path, capsys):
    from lingonav.outdir import lock_dir

    out = tmp_path / "r"
    out.mkdir()
    with lock_dir(out):
        t0 = time.perf_counter()
        rc, _, err = cli(capsys, "evaluate", "--data", world["data"], "--task", "roomnav", "--split", "train", "--out", out)
        assert_clean(rc, err, 2, f"another lingonav run is writing here (pid {os.getpid()})")
        assert time.perf_counter() - t0 < 10
        rc, _, err = cli(capsys, "dataset", "generate", "--out", out, "--houses", "3", "--backend", "inprocess")
        assert_clean(rc, err, 2, "another lingonav run")
    assert cli(capsys, "evaluate", "--data", world["data"], "--task", "roomnav", "--split", "train", "--out", out)[0] == 0
    assert (out / ".lingonav.lock").read_bytes() == b""  # released, and names no pid when idle


def test_stale_tmp_files_are_removed_and_the_rerun_is_identical(world, tmp_path, capsys):
    out = tmp_path / "d"
    shutil.copytree(world["data"], out)
    (out / "shards" / ".house_000000.json.1234.tmp").write_text("half")
    (out / "pointnav" / "train.jsonl.gz.tmp").write_text("half")
    generate_dataset(SPEC, out)
    assert not list(out.rglob("*.tmp"))
    for p in world["data"].rglob("*"):
        if p.is_file():
            assert (out / p.relative_to(world["data"])).read_bytes() == p.read_bytes(), p


def test_truncated_last_line_is_reported_by_report_and_repaired_by_evaluate(world, tmp_path, capsys):
    run = tmp_path / "run"
    shutil.copytree(world["run"], run)
    log = run / "trajectories.jsonl"
    lines = log.read_text().splitlines(keepends=True)
    log.write_text("".join(lines[:-1]) + lines[-1][: len(lines[-1]) // 2])
    rc, text, _ = cli(capsys, "report", run, "--details", "0", "--frames", "0")
    assert rc == 0 and "was cut off by an interrupted run" in text
    rc, _, err = cli(capsys, "data", "check", run)
    assert_clean(rc, err, 2, "was cut off by an interrupted run")  # the summary no longer matches the log, and why
    rc, text, _ = cli(capsys, "evaluate", "--data", world["data"], "--task", "roomnav", "--split", "train", "--out", run)
    assert rc == 0 and "repaired:" in text and "cut it off" in text
    assert len(log.read_text().splitlines()) == len(lines)


def test_two_logged_copies_of_an_episode_are_reported(world, tmp_path, capsys):
    run = tmp_path / "run"
    shutil.copytree(world["run"], run)
    log = run / "trajectories.jsonl"
    log.write_text(log.read_text() * 2)
    rc, _, err = cli(capsys, "data", "check", run)
    assert_clean(rc, err, 2, "logged twice")


def test_killed_parent_leaves_no_workers(tmp_path):
    out = tmp_path / "d"
    code = ("from lingonav.datasets.generate import DatasetSpec, generate_dataset; from lingonav.parallel import Executor; "
            f"generate_dataset(DatasetSpec(tasks=('pointnav',), houses=40, episodes=3, seed=1, rooms=(8, 12)), {str(out)!r}, "
            "executor=Executor('local', workers=2))")
    proc = subprocess.Popen([sys.executable, "-c", code])

    def children(pid: int) -> list[int]:
        kids = []
        for d in Path("/proc").iterdir():
            if d.name.isdigit():
                try:
                    if int((d / "stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                        kids.append(int(d.name))
                except (OSError, ValueError, IndexError):
                    pass
        return kids

    deadline = time.time() + 60
    while time.time() < deadline and not list((out / "shards").glob("*.json")):
        time.sleep(0.05)
    workers = children(proc.pid)
    assert workers, "the pool did not start"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    deadline = time.time() + 10
    alive = workers
    while time.time() < deadline and alive:
        time.sleep(0.2)
        alive = [w for w in alive if Path(f"/proc/{w}").exists() and "Z" not in (Path(f"/proc/{w}/stat").read_text().split()[2:3] or ["Z"])]
    assert not alive, f"workers {alive} outlived their parent"


# --- 5. time bounds ---------------------------------------------------------------------------
def test_a_ray_address_that_does_not_answer_fails_in_seconds(tmp_path, capsys):
    t0 = time.perf_counter()
    rc, _, err = cli(capsys, "dataset", "generate", "--out", tmp_path / "d", "--houses", "3", "--backend", "ray",
                     "--address", "127.0.0.1:1")
    assert time.perf_counter() - t0 < 30
    assert_clean(rc, err, 2, "no Ray cluster answers at '127.0.0.1:1'")
    rc, _, err = cli(capsys, "dataset", "generate", "--out", tmp_path / "d", "--houses", "3", "--backend", "ray",
                     "--address", "not an address")
    assert_clean(rc, err, 2, "--address")


def test_a_run_far_beyond_a_normal_job_prints_an_estimate_first(monkeypatch, tmp_path, capsys):
    import lingonav.datasets.generate as gen

    def stop(*_a: object, **_k: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(gen, "generate_dataset", stop)
    rc, text, err = cli(capsys, "dataset", "generate", "--out", tmp_path / "d", "--houses", "3", "--episodes", "100000",
                        "--backend", "inprocess")
    assert rc == 130 and "a large run" in text and "roughly" in text and "interrupted" in err
    assert gen.estimate_seconds(DatasetSpec(tasks=("pointnav",), houses=20, episodes=10)) < 60


# --- 7. the LLM client --------------------------------------------------------------------------
class _LLM:
    """An OpenAI-compatible server on loopback answering from a script of behaviours."""

    GOOD = {"target": "fridge", "replacement": "bar stool", "verb": "sit on",
            "instruction": "Exit the den and go into the kitchen and sit on the bar stool."}  # fmt: skip

    def __init__(self) -> None:
        from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

        self.script: list[str] = []
        outer = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args: object) -> None:
                return

            def do_POST(self) -> None:
                self.rfile.read(int(self.headers["Content-Length"]))
                mode = outer.script.pop(0) if outer.script else "good"
                if mode == "hang":
                    time.sleep(1.0)
                    return
                status, ctype, body = 200, "application/json", None
                content = json.dumps(outer.GOOD)
                if mode == "500":
                    status, body = 500, b'{"error": {"message": "boom"}}'
                elif mode == "html":
                    ctype, body = "text/html", b"<html><body>502 Bad Gateway</body></html>"
                elif mode == "truncated":
                    body = b'{"id": "x", "choices": [{"index": 0, "mess'
                elif mode == "garbage":
                    content = "The fridge? I would pick a stool."
                elif mode == "schema":
                    content = json.dumps({"answer": "bar stool"})
                elif mode == "refusal":
                    content = "I'm sorry, but I can't help with that."
                elif mode == "route":
                    content = json.dumps({**outer.GOOD, "instruction": "Walk into the room and sit on the bar stool."})
                if body is None:
                    body = json.dumps({"id": "x", "object": "chat.completion", "created": 0, "model": "m", "choices": [
                        {"index": 0, "finish_reason": "stop", "message": {"role": "assistant", "content": content}}]}).encode()
                try:
                    self.send_response(status)
                    self.send_header("Content-Type", ctype)
                    self.send_header("Content-Length", str(len(body)))
                    self.end_headers()
                    self.wfile.write(body)
                except (BrokenPipeError, ConnectionResetError):
                    pass

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"
        threading.Thread(target=self.httpd.serve_forever, daemon=True).start()

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


@pytest.fixture()
def llm():
    pytest.importorskip("openai")
    s = _LLM()
    yield s
    s.close()


REQ_TEXT = "Exit the den and go into the kitchen and open the fridge."


def _rewriter(url: str, retries: int = 8, max_failures: int = 10, timeout: float = 0.4):
    from lingonav.language.rewriter import LLMConfig, LLMRewriter

    return LLMRewriter(LLMConfig(base_url=url, model="m", timeout=timeout, retries=retries, max_consecutive_failures=max_failures))


def test_llm_failure_kinds_are_told_apart_and_reported_with_the_server(llm):
    from lingonav.language.rewriter import RewriteRequest

    llm.script = ["500", "html", "truncated", "garbage", "schema", "refusal", "route", "hang"]
    rw = _rewriter(llm.url)
    out = rw.rewrite(RewriteRequest(REQ_TEXT, "kitchen", ("refrigerator",), seed=1))
    assert out.new_object == "bar stool"
    f = rw.counters.failures()
    assert f == {"connect": 0, "timeout": 1, "http_status": 1, "non_json": 3, "schema": 1, "refusal": 1, "rules": 1}
    rep = rw.report()
    assert rep["server"] == llm.url and rep["counters"]["http_status"] == {"500": 1} and rep["counters"]["accepted"] == 1
    json.dumps(rep)  # goes into the result files as is
    line = rw.summary_line()
    assert llm.url in line and "timeout 1" in line and "non json 3" in line and "HTTP 500: 1" in line


def test_llm_connect_errors_and_early_stop(llm):
    from lingonav.language.rewriter import LLMUnavailable, RewriteError, RewriteRequest

    dead = "http://127.0.0.1:1/v1"
    rw = _rewriter(dead, retries=2, max_failures=5)
    req = RewriteRequest(REQ_TEXT, "kitchen", (), seed=1)
    with pytest.raises(RewriteError):
        rw.rewrite(req)  # 3 failed requests: not yet the limit
    t0 = time.perf_counter()
    with pytest.raises(LLMUnavailable, match=r"127\.0\.0\.1:1.*stopped after 5 failed requests in a row.*connect 5"):
        rw.rewrite(req)
    with pytest.raises(LLMUnavailable):
        rw.rewrite(req)  # stays stopped: no more requests
    assert rw.counters.requests == 5 and rw.counters.connect_errors == 5 and time.perf_counter() - t0 < 10
    assert not isinstance(LLMUnavailable("x"), RewriteError)  # per-item fallbacks do not swallow it
    # A success resets the count.
    llm.script = ["500", "500", "good", "500", "500", "good"]
    ok = _rewriter(llm.url, retries=4, max_failures=3)
    ok.rewrite(req)
    ok.rewrite(req)
    assert ok.counters.accepted == 2 and ok.counters.consecutive_failures == 0


def test_route_must_be_kept():
    from lingonav.language.rewriter import check_route_kept

    check_route_kept(REQ_TEXT, "Exit the den and go into the kitchen and sit on the bar stool.", "bar stool")
    check_route_kept("Go to the bathroom next to the bedroom and clean the mirror", "go to the bathroom next to the bedroom "
                     "and fold the towel", "towel")
    for bad in ("Walk into the room and grab the toaster.", "Exit the den and go into the garage and sit on the bar stool.",
                "Exit the den and go into the kitchen and open the fridge.", "Exit the den and sit on the bar stool."):
        with pytest.raises(ValueError):
            check_route_kept(REQ_TEXT, bad, "bar stool" if "stool" in bad else "toaster")
    # A human instruction whose object lingonav does not know: only a few words may change.
    check_route_kept("Go upstairs to the office and dust the gramophone", "Go upstairs to the office and water the fern", "fern")
    with pytest.raises(ValueError):
        check_route_kept("Go upstairs to the office and dust the gramophone", "Walk into the room and water the fern", "fern")


def test_llm_config_rejects_bad_values():
    from lingonav.language.rewriter import LLMConfig

    for kw in ({"base_url": "127.0.0.1:8080"}, {"timeout": 0}, {"timeout": float("nan")}, {"retries": -1},
               {"max_consecutive_failures": -1}):
        with pytest.raises(OptionError):
            LLMConfig(**{"base_url": "http://127.0.0.1:1/v1", "model": "m", **kw})


# --- 8. report --serve serves the report only ---------------------------------------------------
def test_serve_shows_only_the_report_and_its_assets(world, tmp_path):
    from lingonav.report import FrameOptions, ReportOptions, build_report
    from lingonav.report.serve import make_server

    (tmp_path / "secret.txt").write_text("sibling")
    out = tmp_path / "rep.html"
    rep = build_report([world["run"]], out, ReportOptions(details=1, frames=FrameOptions(max_frames=0)))
    os.symlink(tmp_path / "secret.txt", rep.assets / "link.txt")
    server = make_server(rep, out, port=0)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    base = f"http://127.0.0.1:{server.server_address[1]}"
    try:
        assert "ln-data" in urllib.request.urlopen(f"{base}/rep.html", timeout=10).read().decode()
        assert "ln-data" in urllib.request.urlopen(f"{base}/", timeout=10).read().decode()
        assert urllib.request.urlopen(f"{base}/rep_assets/episodes/0.js", timeout=10).status == 200
        for path in ("/secret.txt", "/rep_assets/", "/rep_assets", "/rep_assets/../secret.txt", "/rep_assets/%2e%2e/secret.txt",
                     "/rep_assets/link.txt", "//etc/passwd", "/rep_assets/episodes/"):
            with pytest.raises(urllib.error.HTTPError) as e:
                urllib.request.urlopen(base + path, timeout=10)
            assert e.value.code == 404, path
    finally:
        server.shutdown()
        server.server_close()
