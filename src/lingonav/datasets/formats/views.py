"""The 36 discretised views of a Matterport3D panorama (R2R's precomputed-feature layout).

The Matterport3D simulator's discretised views are 12 headings x 3 elevations. View index
``ix`` (0-35) has

* heading ``(ix % 12) * 30`` degrees, absolute (0 = +y / north, clockwise, as everywhere in
  lingonav and in the simulator), and
* elevation ``(ix // 12 - 1) * 30`` degrees: views 0-11 look 30 degrees down, 12-23 level,
  24-35 30 degrees up.

This is the order in which R2R's ``precompute_img_features.py`` walks the panorama (start at
heading 0, elevation -30 degrees; turn right 30 degrees per view; look up after every 12), and
the order of :func:`lingonav.sim.render.panorama_view_angles` with ``n_views=36``. Each view
is 640 x 480 pixels with a 60 degree vertical field of view in the R2R features.
"""

from __future__ import annotations

import math

import numpy as np

NUM_VIEWS = 36
NUM_HEADINGS = 12
NUM_ELEVATIONS = 3
VIEW_STEP = math.radians(30.0)
#: Image size and vertical field of view (degrees) of the R2R view features.
IMAGE_WIDTH = 640
IMAGE_HEIGHT = 480
VFOV_DEG = 60.0


def view_heading(ix: int | np.ndarray) -> np.ndarray | float:
    """Absolute heading (radians, ``[0, 2 pi)``) of view index ``ix``."""
    out = (np.asarray(ix) % NUM_HEADINGS) * VIEW_STEP
    return float(out) if np.ndim(out) == 0 else out


def view_elevation(ix: int | np.ndarray) -> np.ndarray | float:
    """Elevation (radians: -pi/6, 0, +pi/6) of view index ``ix``."""
    out = (np.asarray(ix) // NUM_HEADINGS - 1) * VIEW_STEP
    return float(out) if np.ndim(out) == 0 else out


def view_angles() -> tuple[np.ndarray, np.ndarray]:
    """``(headings, elevations)`` of all 36 views, radians, indexed by view index."""
    ix = np.arange(NUM_VIEWS)
    return np.asarray(view_heading(ix), dtype=float), np.asarray(view_elevation(ix), dtype=float)


def view_index(heading: float | np.ndarray, elevation: float | np.ndarray = 0.0) -> np.ndarray | int:
    """The view whose centre is nearest to ``(heading, elevation)`` (radians).

    Heading is rounded to the nearest multiple of 30 degrees (modulo 360); elevation to the
    nearest of -30, 0, +30 degrees (clipped), as the simulator picks a candidate's view.
    """
    h = np.asarray(heading, dtype=float)
    e = np.asarray(elevation, dtype=float)
    hi = np.rint(np.mod(h, 2 * math.pi) / VIEW_STEP).astype(np.int64) % NUM_HEADINGS
    ei = np.clip(np.rint(e / VIEW_STEP).astype(np.int64) + 1, 0, NUM_ELEVATIONS - 1)
    out = ei * NUM_HEADINGS + hi
    return int(out) if np.ndim(out) == 0 else out


def angle_features(heading: float | np.ndarray, elevation: float | np.ndarray, repeat: int = 32) -> np.ndarray:
    """R2R-EnvDrop style angle encoding: ``[sin h, cos h, sin e, cos e]`` tiled ``repeat`` times.

    ``repeat=32`` gives the 128-dimensional vector of the EnvDrop / HAMT codebases. The last
    axis of the result has ``4 * repeat`` entries; leading axes follow the inputs' broadcast.
    """
    h, e = np.broadcast_arrays(np.asarray(heading, dtype=np.float32), np.asarray(elevation, dtype=np.float32))
    base = np.stack([np.sin(h), np.cos(h), np.sin(e), np.cos(e)], axis=-1)
    return np.tile(base, repeat).astype(np.float32)


def relative_view_angles(agent_heading: float, agent_elevation: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Heading and elevation of each of the 36 views relative to the agent's (radians).

    Heading differences are wrapped to ``(-pi, pi]`` (negative = to the left).
    """
    h, e = view_angles()
    rel = np.pi - np.mod(np.pi - (h - agent_heading), 2 * np.pi)
    return rel, e - agent_elevation
