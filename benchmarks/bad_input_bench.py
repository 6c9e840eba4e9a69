"""Bad-input audit (issue 23): outcomes of the category table and the fuzz suite, and the cost model of
``dataset generate``'s run estimate.

Run: ``.venv/bin/python benchmarks/bad_input_bench.py [--fuzz-scale 1] [--houses 6]``. Prints a
table and writes ``benchmarks/results/bad_input_bench.json``.

- **Audit.** Runs ``tests/test_errors.py`` (one case per category of the audit: bad scenes,
  episodes, arguments, outputs, reuse, faults, LLM server, ``report --serve``) and
  ``tests/test_fuzz.py`` (Hypothesis over the loaders and the command line; ``--fuzz-scale``
  multiplies its examples, above 1 with fresh random cases) under pytest, and counts passed,
  failed and skipped cases from the JUnit report, with the wall time of each file. A failed
  case is a traceback, a hang or a wrong result.
- **Estimate.** Times ``generate_dataset`` in one process on ``--houses`` houses of 5-10 rooms with
  1 and 40 episodes per house of every dataset task, and compares the measured seconds per
  house with :func:`lingonav.datasets.generate.estimate_seconds`, which the CLI uses to
  print an estimate before runs longer than 10 minutes.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from pathlib import Path

from rich.console import Console
from rich.table import Table

ROOT = Path(__file__).resolve().parents[1]


def run_suite(test_file: str, env: dict[str, str]) -> dict[str, object]:
    with tempfile.TemporaryDirectory() as d:
        xml = Path(d) / "junit.xml"
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", test_file, f"--junitxml={xml}"],
                              cwd=ROOT, env=env, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        suite = ET.parse(xml).getroot()
        suite = suite if suite.tag == "testsuite" else suite.find("testsuite")
        assert suite is not None
        n = int(suite.get("tests", 0))
        failed = int(suite.get("failures", 0)) + int(suite.get("errors", 0))
        skipped = int(suite.get("skipped", 0))
    return {"file": test_file, "cases": n, "passed": n - failed - skipped, "failed": failed, "skipped": skipped,
            "wall_s": round(wall, 1), "exit": proc.returncode}


def time_generation(houses: int) -> dict[str, object]:
    from lingonav.datasets.generate import (
        DatasetSpec,
        dataset_tasks,
        estimate_seconds,
        generate_dataset,
    )

    out = {}
    for episodes in (1, 40):
        spec = DatasetSpec(tasks=dataset_tasks(), houses=houses, episodes=episodes, seed=11, rooms=(5, 10))
        with tempfile.TemporaryDirectory() as d:
            t0 = time.perf_counter()
            generate_dataset(spec, Path(d) / "data")
            wall = time.perf_counter() - t0
        out[f"episodes_{episodes}"] = {"measured_s_per_house": round(wall / houses, 3),
                                       "estimated_s_per_house": round(estimate_seconds(spec) / houses, 3)}
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--fuzz-scale", type=float, default=1.0, help="multiply the fuzz suite's examples (default 1)")
    ap.add_argument("--houses", type=int, default=6, help="houses for the estimate check (default 6)")
    args = ap.parse_args()
    env = dict(os.environ, LINGONAV_FUZZ_SCALE=str(args.fuzz_scale))
    suites = [run_suite("tests/test_errors.py", env), run_suite("tests/test_fuzz.py", env)]
    gen = time_generation(args.houses)
    doc = {
        "size": "default" if args.fuzz_scale == 1 else f"fuzz x{args.fuzz_scale:g}",
        "settings": {"fuzz_scale": args.fuzz_scale, "houses": args.houses},
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count()},
        "suites": suites,
        "generation_estimate": gen,
    }
    res = ROOT / "benchmarks" / "results" / "bad_input_bench.json"
    res.write_text(json.dumps(doc, indent=2) + "\n")
    t = Table(title="Bad-input audit")
    for c in ("file", "cases", "passed", "failed", "skipped", "wall s"):
        t.add_column(c, justify="left" if c == "file" else "right")
    for s in suites:
        t.add_row(str(s["file"]), *(str(s[k]) for k in ("cases", "passed", "failed", "skipped", "wall_s")))
    c = Console()
    c.print(t)
    for k, v in gen.items():
        c.print(f"generation, {k.replace('_', ' ')} per house: measured {v['measured_s_per_house']} s, "
                f"estimated {v['estimated_s_per_house']} s")
    c.print(f"wrote {res}")


if __name__ == "__main__":
    main()
