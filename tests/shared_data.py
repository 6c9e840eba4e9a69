"""Where the shared test data lives: ``$LINGONAV_SHARED_DATA``, else ``shared/data`` beside the
repository (as CI lays it out), else ``/work/shared/data``."""

from __future__ import annotations

import os
from pathlib import Path


def _find() -> Path:
    env = os.environ.get("LINGONAV_SHARED_DATA")
    if env:
        return Path(env)
    beside = Path(__file__).resolve().parents[2] / "shared" / "data"
    if beside.is_dir():
        return beside
    return Path("/work/shared/data")


SHARED_DATA = _find()
MP3D = SHARED_DATA / "mp3d"
