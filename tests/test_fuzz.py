"""Fuzzing the loaders and the command line (Hypothesis): a valid result or a clean error, never a
traceback, never a hang.

Loaders: valid files of every format lingonav reads (its own scenes, episode files, dataset
manifests, run directories, settings files; and the real formats it exports and reads back:
MP3D connectivity, R2R and REVERIE episodes and results, REVERIE boxes, Habitat PointNav) are
mutated - a value anywhere replaced by a wrong type, NaN, infinity, a huge or negative
number, an empty string or container; a key deleted; a list element duplicated or dropped;
the bytes truncated - and loaded. Each case must give a valid object (and, for episodes, one
that runs in its task) or raise one of lingonav's error types.

Command line: every command is run in-process with a mix of good and bad values for its
options (negative, zero, huge, NaN, junk, missing paths, files for directories); the exit
status must be 0 (with a result that checks), 2 (argparse or a lingonav error) or 1 (an
operating-system error), with no traceback and no "unexpected" (a bug).

Every case runs under a time limit (:data:`CASE_TIMEOUT_S`, SIGALRM); Hypothesis runs
derandomized (the same cases every run) with small example counts so the suite takes well
under two minutes; ``LINGONAV_FUZZ_SCALE=10`` runs ten times as many fresh random cases.
"""

from __future__ import annotations

import copy
import gzip
import io
import itertools
import json
import math
import os
import shutil
import signal
from collections.abc import Callable, Iterator
from contextlib import contextmanager, redirect_stderr, redirect_stdout
from pathlib import Path
from typing import Any

import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lingonav.cli import main
from lingonav.datasets.generate import DatasetSpec, generate_dataset
from lingonav.errors import LingonavError
from lingonav.evaluation.evaluate_cli import run_evaluation

#: Seconds one case may take before it counts as a hang.
CASE_TIMEOUT_S = 20

#: ``LINGONAV_FUZZ_SCALE=10`` runs ten times the examples, with fresh random cases (a deeper hunt).
SCALE = float(os.environ.get("LINGONAV_FUZZ_SCALE", "1"))
FUZZ = settings(max_examples=max(1, int(40 * SCALE)), deadline=None, derandomize=SCALE == 1, database=None,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


def examples(n: int) -> int:
    return max(1, int(n * SCALE))


class Hang(BaseException):
    """Raised by the alarm: a case ran past its time limit (BaseException: no handler swallows it)."""


@contextmanager
def time_limit(seconds: float = CASE_TIMEOUT_S) -> Iterator[None]:
    def on_alarm(_sig: int, _frame: Any) -> None:
        raise Hang(f"the case ran longer than {seconds} s")

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


_counter = itertools.count()


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """A small dataset, a run on it, and an export of it to the real formats."""
    root = tmp_path_factory.mktemp("fuzz")
    data = root / "data"
    generate_dataset(DatasetSpec(tasks=("pointnav", "roomnav", "vln", "objectnav"), houses=3, episodes=2, seed=5,
                                 rooms=(3, 4)), data)
    run = root / "run"
    run_evaluation(str(data), "roomnav", "random", "train", str(run), quiet=True)
    export = root / "export"
    assert main(["data", "export", "--dataset", str(data), "--features", "none", "--out", str(export)]) == 0
    return {"root": root, "data": data, "run": run, "export": export,
            "scene": sorted((data / "scenes").glob("*.json"))[0]}


def fresh(world: dict[str, Path]) -> Path:
    p = world["root"] / f"case{next(_counter)}"
    p.mkdir()
    return p


# --- mutations ----------------------------------------------------------------------------------
BAD = [None, True, False, -1, 0, 1, 2**63, 10**30, -1e308, 1e308, math.nan, math.inf, -math.inf, 0.5, "", "x",
       "house_000000", "NaN", [], [None], [0, 0], {}, {"a": 1}, [[1, 2]], "é\x00"]  # fmt: skip


@st.composite
def mutated(draw: Any, doc: Any, max_ops: int = 3) -> Any:
    """``doc`` with 1..max_ops mutations at random places (see the module docstring)."""
    doc = copy.deepcopy(doc)
    for _ in range(draw(st.integers(1, max_ops))):
        parent, key = None, None
        node = doc
        while isinstance(node, (dict, list)) and node and draw(st.integers(0, 3)) > 0:
            keys = list(node) if isinstance(node, dict) else list(range(len(node)))
            k = draw(st.sampled_from(keys))
            parent, key, node = node, k, node[k]
        if parent is None:
            continue
        op = draw(st.sampled_from(["replace", "replace", "replace", "delete", "duplicate", "drop"]))
        if op == "replace":
            parent[key] = copy.deepcopy(draw(st.sampled_from(BAD)))
        elif op == "delete":
            if isinstance(parent, dict):
                del parent[key]
            else:
                parent.pop(key)
        elif op == "duplicate" and isinstance(parent, list):
            parent.insert(key, copy.deepcopy(parent[key]))
        elif op == "drop" and isinstance(node, list) and node:
            node.pop(draw(st.integers(0, len(node) - 1)))
    return doc


def expect_clean(fn: Callable[[], Any]) -> Any:
    """``fn()`` under the time limit: its value, or None for a lingonav error; anything else fails the test."""
    with time_limit():
        try:
            return fn()
        except LingonavError:
            return None


def _episode_records(path: Path) -> list[dict]:
    return [json.loads(x) for x in gzip.decompress(path.read_bytes()).decode().splitlines() if x.strip()]


# --- lingonav's own formats ---------------------------------------------------------------------
@FUZZ
@given(data=st.data())
def test_fuzz_scene_files(world, data):
    from lingonav.world.io import load_scene

    src = world["scene"]
    doc = data.draw(mutated(json.loads(src.read_text())))
    d = fresh(world)
    p = d / src.name
    shutil.copy(src.with_suffix(".npz"), p.with_suffix(".npz"))
    p.write_text(json.dumps(doc))
    scene = expect_clean(lambda: load_scene(p))
    if scene is not None:
        s = scene.summary()
        assert all(math.isfinite(v) for v in (*scene.origin, scene.resolution, *s["size_m"]))


TASK_SPLITS = [("pointnav", "train"), ("roomnav", "train"), ("vln", "train"), ("objectnav", "val_unseen")]


@settings(FUZZ, max_examples=examples(60))
@given(data=st.data())
def test_fuzz_episode_files_and_run_what_loads(world, data):
    """A mutated episode record either fails cleanly at loading or checking, or runs in its task."""
    from lingonav.agents.baselines import make_agent
    from lingonav.datasets.episodes import read_episodes
    from lingonav.datasets.generate import Dataset
    from lingonav.datasets.validate import check_episodes_in_scenes
    from lingonav.evaluation.runner import evaluate

    task, split = data.draw(st.sampled_from(TASK_SPLITS))
    recs = _episode_records(world["data"] / task / f"{split}.jsonl.gz")
    k = data.draw(st.integers(0, len(recs) - 1))
    recs[k] = data.draw(mutated(recs[k]))
    d = fresh(world)
    f = d / f"{split}.jsonl"
    f.write_text("".join(json.dumps(r) + "\n" for r in recs))
    ds = Dataset(world["data"])

    def load_and_run() -> Any:
        eps = read_episodes(f)
        scenes = {sid: ds.scene(sid) for sid in {e.scene_id for e in eps} if sid.startswith("house_")}
        check_episodes_in_scenes(eps, scenes, path=f)
        mine = [e for e in eps if e.episode_id == recs[k].get("episode_id")][:1] or eps[:1]
        return evaluate(make_agent("random", seed=1), task, mine, scenes, batch_size=1)

    res = expect_clean(load_and_run)
    if res is not None:
        assert len(res.results) == 1
        assert all(math.isfinite(v) for v in res.results[0]["metrics"].values() if isinstance(v, float))


@FUZZ
@given(data=st.data())
def test_fuzz_dataset_manifest(world, data):
    from lingonav.datasets.generate import SPLITS, Dataset

    d = fresh(world) / "data"
    shutil.copytree(world["data"], d, ignore=shutil.ignore_patterns("shards"))
    doc = data.draw(mutated(json.loads((d / "dataset.json").read_text())))
    (d / "dataset.json").write_text(json.dumps(doc))

    def load() -> Any:
        ds = Dataset(d)
        return [ds.episodes(t, s) for t in ds.tasks for s in SPLITS]

    expect_clean(load)


@FUZZ
@given(data=st.data())
def test_fuzz_run_directories(world, data):
    from lingonav.datasets.validate import check_run_dir
    from lingonav.report.runs import load_run

    d = fresh(world) / "run"
    shutil.copytree(world["run"], d)
    which = data.draw(st.sampled_from(["metrics.json", "settings.json", "trajectories.jsonl"]))
    if which == "trajectories.jsonl":
        lines = (d / which).read_text().splitlines()
        k = data.draw(st.integers(0, len(lines) - 1))
        lines[k] = json.dumps(data.draw(mutated(json.loads(lines[k]))))
        (d / which).write_text("\n".join(lines) + "\n")
    else:
        (d / which).write_text(json.dumps(data.draw(mutated(json.loads((d / which).read_text())))))
    expect_clean(lambda: check_run_dir(d))
    if expect_clean(lambda: check_run_dir(d, counts=False)) is not None:  # what `lingonav report` checks first
        expect_clean(lambda: load_run(d))


@FUZZ
@given(data=st.data())
def test_fuzz_settings_files_against_a_rerun(world, data):
    from lingonav.outdir import claim, lock_dir

    d = fresh(world)
    doc = {"format": "lingonav.settings", "version": 1, "kind": "run", "settings": {"task": "roomnav", "seed": 0}}
    (d / "settings.json").write_text(json.dumps(data.draw(mutated(doc))))

    def rerun() -> Any:
        with lock_dir(d):
            return claim(d, "run", {"task": "roomnav", "seed": 0})

    expect_clean(rerun)


@settings(FUZZ, max_examples=examples(30))
@given(data=st.data())
def test_fuzz_truncated_and_garbage_bytes(world, data):
    """Any of lingonav's own files cut short or overwritten with junk is a clean error (or still reads)."""
    from lingonav.datasets.episodes import read_episodes
    from lingonav.datasets.formats.check import check_file
    from lingonav.world.io import load_scene

    name = data.draw(st.sampled_from(["scene", "npz", "episodes", "manifest", "log"]))
    d = fresh(world)
    src = {"scene": world["scene"], "npz": world["scene"].with_suffix(".npz"), "episodes": world["data"] / "vln" / "train.jsonl.gz",
           "manifest": world["data"] / "dataset.json", "log": world["run"] / "trajectories.jsonl"}[name]
    raw = src.read_bytes()
    how = data.draw(st.sampled_from(["cut", "junk", "empty"]))
    new = raw[: data.draw(st.integers(0, max(0, len(raw) - 1)))] if how == "cut" else (
        data.draw(st.binary(min_size=1, max_size=64)) if how == "junk" else b"")
    if name in ("scene", "npz"):
        p = d / world["scene"].name
        shutil.copy(world["scene"], p)
        shutil.copy(world["scene"].with_suffix(".npz"), p.with_suffix(".npz"))
        (p if name == "scene" else p.with_suffix(".npz")).write_bytes(new)
        expect_clean(lambda: load_scene(p))
        expect_clean(lambda: check_file(p))
    elif name == "episodes":
        p = d / src.name
        p.write_bytes(new)
        expect_clean(lambda: read_episodes(p))
        expect_clean(lambda: check_file(p))
    elif name == "manifest":
        root = d / "data"
        shutil.copytree(world["data"], root, ignore=shutil.ignore_patterns("shards"))
        (root / "dataset.json").write_bytes(new)
        expect_clean(lambda: check_file(root))
    else:
        run = d / "run"
        shutil.copytree(world["run"], run)
        (run / "trajectories.jsonl").write_bytes(new)
        expect_clean(lambda: check_file(run))


# --- the real formats (as exported and read back) ---------------------------------------------
def _real_cases(world: dict[str, Path]) -> dict[str, tuple[Any, Callable[[Any], Any]]]:
    from lingonav.datasets.formats import habitat, mp3d, r2r, reverie

    ex = world["export"]
    conn = sorted((ex / "connectivity").glob("*_connectivity.json"))[0]
    r2r_eps = json.loads((ex / "R2R_train.json").read_text())
    results = [{"instr_id": f"{e['path_id']}_0", "trajectory": [[v, 0.0, 0.0] for v in e["path"]]} for e in r2r_eps]
    box = sorted((ex / "BBoxes").glob("*.json"))[0]
    hab = json.loads(gzip.decompress((ex / "habitat/pointnav/train/train.json.gz").read_bytes()))
    return {
        "connectivity": (json.loads(conn.read_text()), lambda d: mp3d.parse_connectivity(d, source="c.json")),
        "r2r": (r2r_eps, lambda d: r2r.parse_r2r_episodes(d, source="r2r.json")),
        "r2r_results": (results, lambda d: r2r.parse_r2r_results(d, source="res.json")),
        "reverie": (json.loads((ex / "REVERIE_train.json").read_text()), lambda d: reverie.parse_reverie_episodes(d, source="rev.json")),
        "bbox": (json.loads(box.read_text()), lambda d: reverie.parse_bbox_file(d, source=box.name)),
        "habitat_pointnav": (hab, lambda d: habitat.parse_habitat_pointnav(d, source="hab.json")),
    }


@settings(FUZZ, max_examples=examples(60))
@given(data=st.data())
def test_fuzz_real_format_parsers(world, data):
    cases = _real_cases(world)
    name = data.draw(st.sampled_from(sorted(cases)))
    doc, parse = cases[name]
    expect_clean(lambda: parse(data.draw(mutated(doc))))


# --- the command line ----------------------------------------------------------------------------
INTS = ["-1", "0", "1", "2", "3", "1.5", "nan", "inf", "1e9", "10**9", "99999999999999999999", "x", ""]


def _paths(world: dict[str, Path], d: Path) -> dict[str, str]:
    f = d / "a_file"
    f.write_text("x")
    return {"missing": str(d / "missing"), "file": str(f), "under_file": str(f / "sub"), "dir": str(d),
            "scene": str(world["scene"]), "data": str(world["data"]), "run": str(world["run"])}


def _commands(world: dict[str, Path], d: Path) -> dict[str, tuple[list[str], dict[str, list[str]]]]:
    """command -> (fixed arguments with good values, {option: candidate values good and bad})."""
    p = _paths(world, d)
    out = str(d / "out")
    ex = world["export"]
    return {
        "world generate": (["world", "generate", "--no-png", "--out", out],
                           {"--seed": ["0", *INTS], "--rooms": ["3", "4-5", "0", "2", "33", "5-3", "x", "-3", "3-"],
                            "--count": ["1", *INTS], "--out": [out, p["file"], p["under_file"], ""]}),
        "world show": (["world", "show", p["scene"], "--png", str(d / "s.png")],
                       {"--png": [str(d / "s.png"), p["dir"], str(d / "s.txt"), p["under_file"] + ".png"], "--no-graph": []}),
        "dataset generate": (["dataset", "generate", "--backend", "inprocess", "--houses", "3", "--episodes", "1",
                              "--rooms", "3", "--task", "pointnav", "--out", out],
                             {"--houses": ["3", *INTS], "--episodes": ["1", *INTS], "--rooms": ["3", "0", "33", "x"],
                              "--seed": ["0", *INTS], "--task": ["pointnav", "vln", "teleport", "pointnav,", ",", ""],
                              "--workers": ["1", *INTS], "--out": [out, p["file"], p["under_file"]], "--force": []}),
        "evaluate": (["evaluate", "--data", p["data"], "--task", "roomnav", "--split", "train", "--limit", "1", "--out", out],
                     {"--data": [p["data"], p["missing"], p["file"], p["dir"]], "--task": ["roomnav", "vln", "teleport", ""],
                      "--agent": ["random", "expert", "oracle"], "--split": ["train", "test", "holdout"],
                      "--limit": ["1", *INTS], "--batch-size": ["2", *INTS], "--seed": ["0", *INTS],
                      "--workers": ["1", *INTS], "--out": [out, p["file"], p["under_file"], p["run"]]}),
        "report": (["report", p["run"], "--details", "0", "--frames", "0", "--out", str(d / "r.html")],
                   {"--details": ["0", "all", "-1", "x"], "--frames": ["0", *INTS], "--page-size": ["10", *INTS],
                    "--seed": ["0", *INTS], "--out": [str(d / "r.html"), p["dir"], str(d / "r.txt")],
                    "--data": [p["data"], p["missing"], p["file"]]}),
        "data check": (["data", "check", p["run"]],
                       {"--kind": ["lingonav_run", "r2r", "connectivity", "nonsense"], "--connectivity": [str(ex / "connectivity"),
                        p["missing"], p["file"]], "--skip-bad": []}),
        "data check file": (["data", "check", str(ex / "R2R_train.json")],
                            {"--connectivity": [str(ex / "connectivity"), p["missing"], p["dir"]], "--skip-bad": [],
                             "--kind": ["r2r", "reverie", "habitat_pointnav", "lingonav_scene", "features"]}),
        # A walk takes a minute to render: only bad values (see LONG below), each must stop before any work.
        "sim play": (["sim", "play", p["scene"], "--size", "16", "--out", str(d / "w.gif")],
                     {"--size": ["0", "-1", "nan", "100000", "x"], "--fps": ["0", "-1", "1.5", "nan", "x", "1000"],
                      "--seed": ["-1", "1.5", "x", ""], "--out": [str(d / "w.txt"), p["dir"], p["under_file"] + ".gif"]}),
        "data export": (["data", "export", "--houses", "1", "--episodes", "1", "--rooms", "3", "--features", "none", "--out", out],
                        {"--houses": ["1", "0", "-1", "x", "1e9"], "--episodes": ["1", "0", "-1", "nan"],
                         "--rooms": ["3", "0", "40", "x"], "--dataset": [p["data"], p["missing"], p["file"]],
                         "--feature-dim": ["-1", "0", "x"], "--out": [out, p["file"], p["under_file"]]}),
        "data reverie-navnf": (["data", "reverie-navnf", "--episodes", str(ex / "REVERIE_val_unseen.json"), "--bboxes",
                                str(ex / "BBoxes"), "--regions", p["missing"], "--connectivity", str(ex / "connectivity"),
                                "--out", out],
                               {"--regions": [p["missing"], p["file"], p["dir"]], "--connectivity": [p["missing"], p["file"]],
                                "--max-pairs": ["1", *INTS], "--landmark-rate": ["0.5", "-1", "2", "nan"],
                                "--min-coverage": ["0.5", "-1", "nan"], "--split": ["val_unseen", "test", ""]}),
        "eval r2r": (["eval", "r2r", "--episodes", str(ex / "R2R_train.json"), "--connectivity", str(ex / "connectivity"),
                      "--results", p["missing"]],
                     {"--n-boot": ["10", *INTS], "--threshold": ["3", "-1", "0", "nan", "inf", "x"],
                      "--results": [p["missing"], p["file"], p["dir"]], "--seed": ["0", *INTS]}),
    }


#: Commands whose valid cases run too long for the suite: they get only bad values.
LONG = {"sim play"}


@settings(FUZZ, max_examples=examples(70))
@given(data=st.data())
def test_fuzz_command_line(world, data):
    d = fresh(world)
    commands = _commands(world, d)
    name = data.draw(st.sampled_from(sorted(commands)))
    argv, options = commands[name]
    argv = list(argv)
    for opt in data.draw(st.lists(st.sampled_from(sorted(options)), min_size=1 if name in LONG else 0, max_size=3,
                                  unique=True)):
        values = options[opt]
        argv += [opt] if not values else [opt, data.draw(st.sampled_from(values))]
    print("case:", argv)  # shown by pytest when the case fails (a hang included)
    err, out = io.StringIO(), io.StringIO()
    with time_limit(), redirect_stderr(err), redirect_stdout(out):
        rc = main(argv)
    text = err.getvalue()
    assert rc in (0, 1, 2), (argv, rc, text[-1500:])
    assert "Traceback" not in text and "unexpected" not in text, (argv, text[-1500:])
    if rc:
        assert "error" in text or "usage" in text, (argv, text[-500:])


BENCH_OPTIONS = {
    "pointnav": ["--houses", "--episodes", "--resolution", "--bc-epochs", "--ppo-steps", "--seed", "--eval-batch"],
    "street": ["--cities", "--regions", "--epochs", "--batch-size", "--lr", "--momentum", "--threads", "--seed"],
    "navnf": ["--houses", "--pairs", "--epochs", "--boot", "--seed"],
    "roomnav": ["--seeds", "--seed", "--threads"],
}


@FUZZ
@given(data=st.data())
def test_fuzz_long_commands_refuse_bad_values_before_starting(data):
    """``bench`` and ``demo`` start long jobs: only invalid values are tried, and each must stop at parsing."""
    family = data.draw(st.sampled_from(sorted(BENCH_OPTIONS) + ["demo"]))
    if family == "demo":
        argv = ["demo", data.draw(st.sampled_from(["--houses", "--episodes", "--seed"])), data.draw(st.sampled_from(["-1", "nan", "x", "1.5", "10**9"]))]
    else:
        opt = data.draw(st.sampled_from(BENCH_OPTIONS[family]))
        argv = ["bench", family, opt, data.draw(st.sampled_from(["-1", "nan", "inf", "x", "10**9", ""]))]
    err = io.StringIO()
    with time_limit(10), redirect_stderr(err), redirect_stdout(io.StringIO()):
        rc = main(argv)
    assert rc == 2 and "usage:" in err.getvalue() and "Traceback" not in err.getvalue(), (argv, err.getvalue()[-800:])
