"""The annotation files DUET / HAMT-style codebases read beside R2R and REVERIE: ``BBoxes.json`` and ``*_enc.json``.

``BBoxes.json`` (REVERIE, merged) is one JSON object keyed by ``"<scan>_<viewpoint>"``; each
value is what the per-viewpoint ``BBoxes/<scan>_<viewpoint>.json`` file holds under its single
key::

    {"<scan>_<viewpoint>": {"<objId>": {"name": "...", "visible_pos": [view, ...],
                                         "bbox2d": [[x, y, w, h], ...]}, ...}, ...}

DUET's REVERIE loader (``reverie/data_utils.py: load_obj2vps``) reads this one file: it splits
each key with ``scan, vp = key.split('_')`` (so scan and viewpoint ids must have no ``_``) and
lists, for every ``"<scan>_<objId>"``, the viewpoints where the object has a non-empty
``visible_pos``; its environment then looks the goal viewpoints of every episode up there, so
every target object must be visible from at least one viewpoint.

``R2R_<split>_enc.json`` / ``REVERIE_<split>_enc.json`` are the episode files with one more
field, ``instr_encodings``: one list of token ids per entry of ``instructions`` (DUET and
HAMT read these, not the plain files, with their BERT tokenizer's ids). lingonav writes them
only when given an encoder (``instruction_encoder=`` of
:func:`lingonav.datasets.formats.export.export_dataset`), e.g. a Hugging Face tokenizer's
``encode``; it ships no tokenizer vocabulary of its own that those models could use.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable, Mapping, Sequence
from os import PathLike
from pathlib import Path
from typing import Any

from lingonav.datasets.formats.reverie import ReverieObjects, parse_bbox_file
from lingonav.errors import FormatError

#: A function from instruction text to token ids (e.g. ``BertTokenizer.encode``).
InstructionEncoder = Callable[[str], Sequence[int]]


def bboxes_json_dict(objects: ReverieObjects) -> dict[str, dict[str, dict[str, Any]]]:
    """The merged ``BBoxes.json`` content of ``objects`` (every viewpoint, sorted keys)."""
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for scan in objects.scans:
        if "_" in scan:
            raise FormatError(f"scan id {scan!r} has a '_': BBoxes.json keys are split on it", field="scan")
        for vp, boxes in sorted(objects.boxes[scan].items()):
            if "_" in vp:
                raise FormatError(f"viewpoint id {vp!r} of {scan} has a '_': BBoxes.json keys are split on it", field="viewpoint")
            out[f"{scan}_{vp}"] = {str(oid): boxes[oid].to_dict() for oid in sorted(boxes)}
    return out


def write_bboxes_json(objects: ReverieObjects, path: str | PathLike[str]) -> Path:
    """Write the merged ``BBoxes.json`` (see the module docstring)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(bboxes_json_dict(objects), separators=(",", ":")) + "\n", encoding="utf-8")
    return p


def parse_bboxes_json(data: Any, *, source: str = "<memory>") -> ReverieObjects:
    """Validate a parsed merged ``BBoxes.json`` and return its boxes.

    A key is split at its first ``_`` (Matterport3D scan ids have none); each value is checked
    like a per-viewpoint box file.
    """
    if not isinstance(data, dict):
        raise FormatError("expected an object keyed by '<scan>_<viewpoint>'", path=source)
    objs = ReverieObjects()
    for key, value in data.items():
        scan, sep, vp = key.partition("_")
        if not sep or not scan or not vp:
            raise FormatError("key is not '<scan>_<viewpoint>'", path=source, record=key)
        parsed = parse_bbox_file({vp: value}, source=source)
        objs.boxes.setdefault(scan, {}).update(parsed)
    return objs


def load_bboxes_json(path: str | PathLike[str]) -> ReverieObjects:
    """Read a merged REVERIE ``BBoxes.json``."""
    from lingonav.datasets.episodes import read_text

    p = Path(path)
    try:
        data = json.loads(read_text(p))
    except json.JSONDecodeError as e:
        raise FormatError(f"not valid JSON ({e.msg} at line {e.lineno} column {e.colno})", path=p) from None
    return parse_bboxes_json(data, source=str(p))


def encoded_records(records: Iterable[Mapping[str, Any]], encoder: InstructionEncoder) -> list[dict[str, Any]]:
    """Episode records (R2R or REVERIE dicts) with ``instr_encodings``: ``encoder`` of each instruction."""
    out = []
    for r in records:
        d = dict(r)
        d["instr_encodings"] = [[int(t) for t in encoder(text)] for text in d.get("instructions", [])]
        out.append(d)
    return out


def write_encoded_episodes(records: Iterable[Mapping[str, Any]], path: str | PathLike[str], encoder: InstructionEncoder) -> Path:
    """Write ``<R2R|REVERIE>_<split>_enc.json``: the records with their ``instr_encodings``."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(json.dumps(encoded_records(records, encoder), separators=(",", ":")) + "\n", encoding="utf-8")
    return p
