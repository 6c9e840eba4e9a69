"""The simulator benchmark: renderer frames/s and GraphSim / GridSim agent-steps/s.

Runs ``render_bench.py`` and ``graphsim_bench.py`` (each prints its own table and writes its
own JSON, with interleaved trials, best and median, and the machine's load) and collects both
into ``results/sim_bench.json`` with the targets of the simulator issue:

- 64x64 RGB: >= 20,000 frames/s at the best batch size (2 cores);
- 128x128 RGB + depth + semantic: >= 5,000 frames/s;
- GraphSim: >= 2,000,000 agent-steps/s at B = 1024 and >= 50x a per-agent networkx loop (and,
  the fair comparison, its speed-up over a plain Python loop on precomputed neighbour tables,
  for step and step + observations);
- rendering 256 frames at 128x128 within 1 GiB of extra memory.

    .venv/bin/python benchmarks/sim_bench.py [--quick] [--out-dir DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).parent


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smoke runs of both benchmarks")
    ap.add_argument("--out-dir", default=str(HERE / "results"), help="where the three JSON files go")
    args = ap.parse_args(argv)
    out_dir = Path(args.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    load_before = os.getloadavg()
    for script in ("render_bench.py", "graphsim_bench.py"):
        cmd = [sys.executable, str(HERE / script), "--out", str(out_dir / script.replace(".py", ".json"))]
        subprocess.run(cmd + (["--quick"] if args.quick else []), check=True)
    load_after = os.getloadavg()
    cpus = os.cpu_count() or 1
    load = max(load_before[0], load_after[0])
    render = json.loads((out_dir / "render_bench.json").read_text())
    graph = json.loads((out_dir / "graphsim_bench.json").read_text())
    out = {
        "benchmark": "sim_bench",
        "size": "quick" if args.quick else "default",
        "machine": {
            "cpus": cpus,
            "load_avg_before": list(load_before),
            "load_avg_after": list(load_after),
            "loaded": load > 1.5 * cpus,
        },
        "render": render,
        "graphsim": graph,
    }
    path = out_dir / "sim_bench.json"
    path.write_text(json.dumps(out, indent=2) + "\n")
    if load > 1.5 * cpus:
        print(f"machine was loaded (load avg {load:.2f} on {cpus} cores)")
    print(f"wrote {path}")
    return out


if __name__ == "__main__":
    main()
