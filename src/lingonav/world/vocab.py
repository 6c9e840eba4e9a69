"""Vocabularies shared by every layer: room types and object categories.

Room types follow the Matterport3D region labels (``house_segmentations/*.house``, region
``label`` codes); object categories follow mpcat40 (Matterport3D's 40-class mapping,
``metadata/mpcat40.tsv``). Fine object names and the room/object priors that the procedural
generator samples from live in :mod:`lingonav.world.priors`.
"""

from __future__ import annotations

#: (lingonav room type, Matterport3D region code, Matterport3D label)
MP3D_REGIONS: tuple[tuple[str, str, str], ...] = (
    ("bathroom", "a", "bathroom (should have a toilet and a sink)"),
    ("bedroom", "b", "bedroom"),
    ("closet", "c", "closet"),
    ("dining room", "d", "dining room (includes 'breakfast rooms' other rooms people mainly eat in)"),
    ("entryway", "e", "entryway/foyer/lobby (should be the front door, not any door)"),
    ("family room", "f", "familyroom/lounge (should be a room that a family hangs out in, not any area with couches)"),
    ("garage", "g", "garage"),
    ("hallway", "h", "hallway"),
    ("library", "i", "library (should be room like a library at a university, not an individual study)"),
    ("laundry room", "j", "laundryroom/mudroom (place where people do laundry, etc.)"),
    ("kitchen", "k", "kitchen"),
    ("living room", "l", "living room (should be the main 'showcase' living room in a house, not any area with couches)"),
    ("meeting room", "m", "meetingroom/conferenceroom"),
    ("lounge", "n", "lounge (any area where people relax in comfy chairs/couches that is not the family room or living room)"),
    ("office", "o", "office (usually for an individual, or a small set of people)"),
    ("porch", "p", "porch/terrace/deck/driveway (must be outdoors on ground level)"),
    ("rec room", "r", "rec/game (should have recreational objects, like pool table, etc.)"),
    ("stairs", "s", "stairs"),
    ("toilet", "t", "toilet (should be a small room with ONLY a toilet)"),
    ("utility room", "u", "utilityroom/toolroom"),
    ("tv room", "v", "tv (must have theater-style seating)"),
    ("gym", "w", "workout/gym/exercise"),
    ("outdoor", "x", "outdoor areas containing grass, plants, bushes, trees, etc."),
    ("balcony", "y", "balcony (must be outside and must not be on ground floor)"),
    ("other room", "z", "other room (it is clearly a room, but the function is not clear)"),
    ("bar", "B", "bar"),
    ("classroom", "C", "classroom"),
    ("dining booth", "D", "dining booth"),
    ("spa", "S", "spa/sauna"),
)

#: lingonav room types, in a fixed order (index = room-type id in semantic images).
ROOM_TYPES: tuple[str, ...] = tuple(r[0] for r in MP3D_REGIONS)
ROOM_TYPE_INDEX: dict[str, int] = {t: i for i, t in enumerate(ROOM_TYPES)}
MP3D_CODE_TO_ROOM: dict[str, str] = {code: t for t, code, _ in MP3D_REGIONS}

#: mpcat40 categories, index = mpcat40 index.
MPCAT40: tuple[str, ...] = (
    "void", "wall", "floor", "chair", "door", "table", "picture", "cabinet", "cushion", "window",
    "sofa", "bed", "curtain", "chest_of_drawers", "plant", "sink", "stairs", "ceiling", "toilet",
    "stool", "towel", "mirror", "tv_monitor", "shower", "column", "bathtub", "counter", "fireplace",
    "lighting", "beam", "railing", "shelving", "blinds", "gym_equipment", "seating", "board_panel",
    "furniture", "appliances", "clothes", "objects", "misc", "unlabeled",
)  # fmt: skip
MPCAT40_INDEX: dict[str, int] = {c: i for i, c in enumerate(MPCAT40)}


def room_type_id(room_type: str) -> int:
    """Index of ``room_type`` in :data:`ROOM_TYPES`; ``ValueError`` listing the choices."""
    try:
        return ROOM_TYPE_INDEX[room_type]
    except KeyError:
        raise ValueError(f"unknown room type {room_type!r}; choose one of: {', '.join(ROOM_TYPES)}") from None
