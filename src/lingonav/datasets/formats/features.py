"""Precomputed view features: R2R's base64 TSV and HDF5 caches, read lazily.

One feature vector per discretised view (36 per viewpoint, in the order of
:mod:`lingonav.datasets.formats.views`) for every ``(scan, viewpoint)``.

* **TSV** (Matterport3DSimulator's ``img_features/ResNet-152-imagenet.tsv``): tab-separated,
  no header, columns ``scanId, viewpointId, image_w, image_h, vfov, features``, where
  ``features`` is the base64 encoding of a little-endian float32 ``(36, D)`` array (D = 2048
  for ResNet-152). :class:`TsvFeatures` memory-maps the file and indexes it once (the byte
  range of every row's ``features``, checked against ``36 * D * 4`` bytes from the base64
  length alone); a row is decoded only when asked for.
* **HDF5** (the HAMT / DUET caches): one dataset per viewpoint named ``"<scan>_<viewpoint>"``,
  shape ``(36, D)``. :class:`Hdf5Features` reads a dataset when asked for (h5py); lingonav
  writes ``scan`` and ``viewpoint`` attributes too, since ids may contain ``_``.
* :class:`ArrayFeatures`: the same interface over arrays in memory.

Every store gives ``get(scan, viewpoint) -> (36, D) float32``; :func:`batch_view_features`
gathers them for the slots of a ``GraphTaskBatch``, the visual input of graph agents.
"""

from __future__ import annotations

import base64
import binascii
import mmap
from collections.abc import Iterable, Iterator, Mapping
from os import PathLike
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from lingonav.datasets.formats.records import Skipped, parse_records
from lingonav.datasets.formats.views import IMAGE_HEIGHT, IMAGE_WIDTH, NUM_VIEWS, VFOV_DEG
from lingonav.errors import FormatError

TSV_FIELDS = ("scanId", "viewpointId", "image_w", "image_h", "vfov", "features")
Key = tuple[str, str]


class ViewFeatures(Protocol):
    """What every feature store provides."""

    num_views: int
    dim: int

    def get(self, scan: str, viewpoint: str) -> np.ndarray: ...
    def keys(self) -> list[Key]: ...
    def __contains__(self, key: object) -> bool: ...
    def __len__(self) -> int: ...
    def close(self) -> None: ...


class ArrayFeatures:
    """Features held in memory: ``{(scan, viewpoint): (num_views, dim) array}``."""

    def __init__(self, features: Mapping[Key, np.ndarray], num_views: int = NUM_VIEWS) -> None:
        self._f = {(str(s), str(v)): np.asarray(a, dtype=np.float32) for (s, v), a in features.items()}
        shapes = {a.shape for a in self._f.values()}
        if len(shapes) > 1:
            raise FormatError(f"feature arrays have different shapes {sorted(shapes)}", field="features")
        shape = shapes.pop() if shapes else (num_views, 0)
        if len(shape) != 2 or shape[0] != num_views:
            raise FormatError(f"expected ({num_views}, D) arrays, got {shape}", field="features")
        self.num_views, self.dim = int(shape[0]), int(shape[1])

    def get(self, scan: str, viewpoint: str) -> np.ndarray:
        try:
            return self._f[(scan, viewpoint)]
        except KeyError:
            raise KeyError(f"no features for scan {scan!r} viewpoint {viewpoint!r}") from None

    def keys(self) -> list[Key]:
        return list(self._f)

    def __contains__(self, key: object) -> bool:
        return key in self._f

    def __len__(self) -> int:
        return len(self._f)

    def close(self) -> None:
        pass


def _b64_decoded_size(mm: mmap.mmap | bytes, a: int, b: int) -> int | None:
    """Decoded byte count of base64 text ``mm[a:b]`` (None if the length is not valid base64)."""
    n = b - a
    if n % 4:
        return None
    pad = (mm[b - 1 : b] == b"=") + (mm[b - 2 : b - 1] == b"=") if n else 0
    return n // 4 * 3 - pad


class TsvFeatures:
    """R2R's TSV view features, memory-mapped and decoded per viewpoint on demand.

    Args:
        path: the ``.tsv`` file.
        num_views: views per viewpoint (36).
        dim: feature size; inferred from the first row when ``None``.
        skip_bad: leave malformed rows out of the index (their errors go to ``skipped``).

    Raises:
        FormatError: naming the file, the row (0-based) and the field, for a row with the
            wrong number of columns, a non-integer image size, a duplicate key, or a
            ``features`` length that is not ``num_views * dim`` float32 values.
    """

    def __init__(
        self, path: str | PathLike[str], *, num_views: int = NUM_VIEWS, dim: int | None = None,
        skip_bad: bool = False, skipped: Skipped | None = None,
    ) -> None:
        self.path = Path(path)
        self.num_views = int(num_views)
        try:
            self._file = open(self.path, "rb")
        except FileNotFoundError:
            raise FormatError("file not found", path=self.path) from None
        if self.path.stat().st_size == 0:
            self._file.close()
            raise FormatError("empty feature file", path=self.path)
        self._mm = mmap.mmap(self._file.fileno(), 0, access=mmap.ACCESS_READ)
        self._index: dict[Key, tuple[int, int, int]] = {}
        self.meta: dict[Key, tuple[int, int, float]] = {}
        self._dim = dim
        src = str(self.path)
        for _ in parse_records(self._rows(), self._index_row, skip_bad=skip_bad, skipped=skipped):
            pass
        if not self._index:
            raise FormatError("no valid rows", path=src)
        assert self._dim is not None
        self.dim = int(self._dim)

    def _rows(self) -> Iterator[tuple[int, int]]:
        mm, pos, end = self._mm, 0, len(self._mm)
        while pos < end:
            nl = mm.find(b"\n", pos)
            stop = end if nl < 0 else nl
            if stop > pos and not (stop == pos + 1 and mm[pos : pos + 1] == b"\r"):
                yield pos, stop
            pos = stop + 1

    def _index_row(self, k: int, span: tuple[int, int]) -> Key:
        mm, (a, b) = self._mm, span
        if mm[b - 1 : b] == b"\r":
            b -= 1
        tabs = []
        p = a
        for _ in range(5):
            t = mm.find(b"\t", p, b)
            if t < 0:
                raise FormatError(f"expected {len(TSV_FIELDS)} tab-separated columns {', '.join(TSV_FIELDS)}", path=str(self.path), record=k)
            tabs.append(t)
            p = t + 1
        if mm.find(b"\t", p, b) >= 0:
            raise FormatError(f"more than {len(TSV_FIELDS)} columns", path=str(self.path), record=k)
        try:
            cols = [mm[s:e].decode("ascii") for s, e in zip([a] + [t + 1 for t in tabs[:4]], tabs)]
        except UnicodeDecodeError:
            raise FormatError("non-ASCII text in the id or size columns", path=str(self.path), record=k) from None
        scan, vp, w, h, vfov = cols
        if not scan or not vp:
            raise FormatError("empty scanId or viewpointId", path=str(self.path), record=k, field="scanId" if not scan else "viewpointId")
        try:
            size = (int(w), int(h), float(vfov))
        except ValueError:
            raise FormatError(f"image_w, image_h, vfov must be numbers, got {w!r}, {h!r}, {vfov!r}", path=str(self.path), record=k, field="image_w") from None
        fa = tabs[4] + 1
        nbytes = _b64_decoded_size(mm, fa, b)
        if nbytes is None or nbytes % 4:
            raise FormatError("features is not base64 float32 data (bad length)", path=str(self.path), record=k, field="features")
        n = nbytes // 4
        if self._dim is None:
            if n == 0 or n % self.num_views:
                raise FormatError(f"{n} values is not a multiple of {self.num_views} views", path=str(self.path), record=k, field="features")
            self._dim = n // self.num_views
        if n != self.num_views * self._dim:
            raise FormatError(
                f"wrong feature dimension: {n} values, expected {self.num_views} x {self._dim}",
                path=str(self.path), record=k, field="features",
            )
        key = (scan, vp)
        if key in self._index:
            raise FormatError(f"duplicate viewpoint {scan}/{vp} (first at row {self._index[key][2]})", path=str(self.path), record=k, field="viewpointId")
        self._index[key] = (fa, b, k)
        self.meta[key] = size
        return key

    def get(self, scan: str, viewpoint: str) -> np.ndarray:
        """The ``(num_views, dim)`` float32 features of one viewpoint (decoded now)."""
        try:
            a, b, k = self._index[(scan, viewpoint)]
        except KeyError:
            raise KeyError(f"no features for scan {scan!r} viewpoint {viewpoint!r} in {self.path}") from None
        try:
            raw = base64.b64decode(self._mm[a:b], validate=True)
        except (binascii.Error, ValueError) as e:
            raise FormatError(f"features is not valid base64 ({e})", path=str(self.path), record=k, field="features") from None
        return np.frombuffer(raw, dtype="<f4").reshape(self.num_views, self.dim)

    def keys(self) -> list[Key]:
        return list(self._index)

    def __contains__(self, key: object) -> bool:
        return key in self._index

    def __len__(self) -> int:
        return len(self._index)

    def close(self) -> None:
        self._mm.close()
        self._file.close()

    def __enter__(self) -> TsvFeatures:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class Hdf5Features:
    """An HDF5 feature cache: datasets ``"<scan>_<viewpoint>"`` of shape ``(num_views, dim)``.

    Opening reads only the metadata (names, shapes, attributes); :meth:`get` reads one dataset.

    Raises:
        FormatError: naming the file and the dataset, for a dataset that is not 2-D with
            ``num_views`` rows, or whose width differs from the others (or from ``dim``).
    """

    def __init__(self, path: str | PathLike[str], *, num_views: int = NUM_VIEWS, dim: int | None = None,
                 skip_bad: bool = False, skipped: Skipped | None = None) -> None:
        import h5py

        self.path = Path(path)
        self.num_views = int(num_views)
        if not self.path.exists():
            raise FormatError("file not found", path=self.path)
        try:
            self._h5 = h5py.File(self.path, "r")
        except OSError as e:
            raise FormatError(f"not an HDF5 file ({e})", path=self.path) from None
        self._names: dict[Key, str] = {}
        self._dim = dim
        names = sorted(self._h5.keys())
        for _ in parse_records(names, self._index_one, skip_bad=skip_bad, skipped=skipped):
            pass
        if not self._names:
            self._h5.close()
            raise FormatError("no feature datasets", path=self.path)
        assert self._dim is not None
        self.dim = int(self._dim)

    def _index_one(self, _k: int, name: str) -> Key:
        import h5py

        ds = self._h5[name]
        if not isinstance(ds, h5py.Dataset):
            raise FormatError("expected a dataset, found a group", path=str(self.path), record=name)
        shape = ds.shape
        if len(shape) != 2 or shape[0] != self.num_views:
            raise FormatError(f"expected shape ({self.num_views}, D), got {shape}", path=str(self.path), record=name, field="shape")
        if self._dim is None:
            self._dim = int(shape[1])
        if shape[1] != self._dim:
            raise FormatError(f"wrong feature dimension {shape[1]}, expected {self._dim}", path=str(self.path), record=name, field="shape")
        if "scan" in ds.attrs and "viewpoint" in ds.attrs:
            key = (str(ds.attrs["scan"]), str(ds.attrs["viewpoint"]))
        else:
            scan, sep, vp = name.partition("_")
            if not sep:
                raise FormatError("dataset name is not <scan>_<viewpoint>", path=str(self.path), record=name)
            key = (scan, vp)
        self._names[key] = name
        return key

    def get(self, scan: str, viewpoint: str) -> np.ndarray:
        try:
            name = self._names[(scan, viewpoint)]
        except KeyError:
            raise KeyError(f"no features for scan {scan!r} viewpoint {viewpoint!r} in {self.path}") from None
        return np.asarray(self._h5[name][...], dtype=np.float32)

    def keys(self) -> list[Key]:
        return list(self._names)

    def __contains__(self, key: object) -> bool:
        return key in self._names

    def __len__(self) -> int:
        return len(self._names)

    def close(self) -> None:
        self._h5.close()

    def __enter__(self) -> Hdf5Features:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def open_features(path: str | PathLike[str], **kwargs: Any) -> TsvFeatures | Hdf5Features:
    """Open a feature file by its suffix: ``.tsv`` or ``.h5`` / ``.hdf5``."""
    p = Path(path)
    if p.suffix == ".tsv":
        return TsvFeatures(p, **kwargs)
    if p.suffix in (".h5", ".hdf5"):
        return Hdf5Features(p, **kwargs)
    raise FormatError("unknown feature file type; expected .tsv, .h5 or .hdf5", path=p)


def validate_all(store: ViewFeatures, *, skip_bad: bool = False, skipped: Skipped | None = None) -> int:
    """Decode every viewpoint and check it is finite; returns how many passed."""

    def one(_k: int, key: Key) -> Key:
        a = store.get(*key)
        if not np.all(np.isfinite(a)):
            raise FormatError(f"non-finite values for {key[0]}/{key[1]}", path=str(getattr(store, "path", "")), record=f"{key[0]}/{key[1]}", field="features")
        return key

    return len(parse_records(store.keys(), one, skip_bad=skip_bad, skipped=skipped))


# --- writing -------------------------------------------------------------------------------
def write_tsv(
    path: str | PathLike[str], items: Iterable[tuple[str, str, np.ndarray]], *,
    image_w: int = IMAGE_WIDTH, image_h: int = IMAGE_HEIGHT, vfov: float = VFOV_DEG,
) -> Path:
    """Write ``(scan, viewpoint, (36, D) array)`` rows in R2R's TSV format (float32, base64)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    vf = int(vfov) if float(vfov).is_integer() else vfov
    with open(p, "wb") as f:
        for scan, vp, arr in items:
            a = np.ascontiguousarray(arr, dtype="<f4")
            f.write(f"{scan}\t{vp}\t{image_w}\t{image_h}\t{vf}\t".encode("ascii"))
            f.write(base64.b64encode(a.tobytes()))
            f.write(b"\n")
    return p


def write_hdf5(path: str | PathLike[str], items: Iterable[tuple[str, str, np.ndarray]]) -> Path:
    """Write ``(scan, viewpoint, (36, D) array)`` as datasets ``"<scan>_<viewpoint>"`` (float32)."""
    import h5py

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(p, "w") as h5:
        for scan, vp, arr in items:
            ds = h5.create_dataset(f"{scan}_{vp}", data=np.asarray(arr, dtype=np.float32))
            ds.attrs["scan"] = scan
            ds.attrs["viewpoint"] = vp
    return p


# --- use by graph agents -------------------------------------------------------------------
def gather(store: ViewFeatures, keys: Iterable[Key | None]) -> np.ndarray:
    """``(B, num_views, dim)`` features of ``keys`` (zeros where a key is ``None``)."""
    ks = list(keys)
    out = np.zeros((len(ks), store.num_views, store.dim), dtype=np.float32)
    for b, k in enumerate(ks):
        if k is not None:
            out[b] = store.get(*k)
    return out


def batch_view_features(batch: Any, store: ViewFeatures, scan_of: Mapping[str, str] | None = None) -> np.ndarray:
    """The current viewpoint's features for every slot of a ``GraphTaskBatch``: ``(B, 36, D)``.

    ``scan_of`` maps a scene id to the feature file's scan id (identity by default); empty
    slots get zeros.
    """
    keys: list[Key | None] = []
    for b in range(batch.num_slots):
        sid = batch.scene_of[b]
        if sid is None:
            keys.append(None)
            continue
        sim = batch.sim(sid)
        node = sim.graph.node_ids[int(sim.nodes[b])]
        keys.append(((scan_of or {}).get(sid, sid), node))
    return gather(store, keys)
