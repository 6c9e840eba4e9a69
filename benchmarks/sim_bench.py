"""The simulator benchmark: renderer frames/s and GraphSim / GridSim agent-steps/s.

Runs ``render_bench.py`` and ``graphsim_bench.py`` (each prints its own table and JSON) and
collects both into ``results/sim_bench.json`` with the targets of the simulator issue:

- 64x64 RGB: >= 20,000 frames/s at the best batch size (2 cores);
- 128x128 RGB + depth + semantic: >= 5,000 frames/s;
- GraphSim: >= 2,000,000 agent-steps/s at B = 1024 and >= 50x a per-agent networkx loop;
- rendering 256 frames at 128x128 within 1 GiB of extra memory.

    .venv/bin/python benchmarks/sim_bench.py
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).parent


def main() -> None:
    for script in ("render_bench.py", "graphsim_bench.py"):
        subprocess.run([sys.executable, str(HERE / script), *sys.argv[1:]], check=True)
    render = json.loads((HERE / "results" / "render_bench.json").read_text())
    graph = json.loads((HERE / "results" / "graphsim_bench.json").read_text())
    out = {"benchmark": "sim_bench", "render": render, "graphsim": graph}
    (HERE / "results" / "sim_bench.json").write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {HERE / 'results' / 'sim_bench.json'}")


if __name__ == "__main__":
    main()
