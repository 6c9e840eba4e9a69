"""Export procedural houses in the formats DUET/HAMT and habitat-lab read, and check them with DUET's own key rules.

    python examples/export_to_duet.py --houses 5 --out export/

Writes connectivity graphs, R2R and REVERIE annotations (train / val_seen / val_unseen),
the merged BBoxes.json DUET's REVERIE loader reads, Habitat PointNav episodes (no scene
asset: the houses are not meshes) and view features. Viewpoint ids have no "_", because
DUET splits "<scan>_<viewpoint>" keys on it.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from lingonav.cli import main as lingonav


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--houses", type=int, default=5)
    p.add_argument("--out", default="export")
    args = p.parse_args()
    rc = lingonav(["data", "export", "--houses", str(args.houses), "--out", args.out])
    if rc:
        raise SystemExit(rc)
    out = Path(args.out)
    boxes = json.loads(next(out.rglob("BBoxes.json")).read_text())
    for key in list(boxes)[:3]:
        scan, vp = key.split("_")  # DUET's own parsing line
        print(f"BBoxes.json key {key!r} -> scan {scan!r}, viewpoint {vp!r}")
    for split in ("train", "val_seen", "val_unseen"):
        files = sorted(out.rglob(f"*{split}*.json"))
        print(split, [f.name for f in files])


if __name__ == "__main__":
    main()
