"""Words for things: synonyms of room types and object names, and the verbs people use with
objects ("open the refrigerator", "sit on the stool"). Shared by the template speaker and the
NAV-NF rewriter."""

from __future__ import annotations

import numpy as np

ROOM_SYNONYMS: dict[str, tuple[str, ...]] = {
    "bathroom": ("bathroom", "washroom", "restroom"),
    "bedroom": ("bedroom", "bed room", "sleeping room"),
    "closet": ("closet", "walk-in closet"),
    "dining room": ("dining room", "dining area"),
    "entryway": ("entryway", "foyer", "entrance hall"),
    "family room": ("family room", "den"),
    "garage": ("garage",),
    "hallway": ("hallway", "hall", "corridor"),
    "library": ("library", "reading room"),
    "laundry room": ("laundry room", "laundry", "mudroom"),
    "kitchen": ("kitchen",),
    "living room": ("living room", "sitting room"),
    "office": ("office", "study"),
    "porch": ("porch", "deck"),
    "rec room": ("rec room", "game room"),
    "toilet": ("toilet", "powder room", "half bath"),
    "utility room": ("utility room", "tool room"),
    "tv room": ("tv room", "media room"),
    "gym": ("gym", "workout room", "exercise room"),
    "balcony": ("balcony",),
}

OBJECT_SYNONYMS: dict[str, tuple[str, ...]] = {
    "refrigerator": ("refrigerator", "fridge"),
    "sofa": ("sofa", "couch"),
    "tv": ("tv", "television"),
    "armchair": ("armchair", "easy chair"),
    "lamp": ("lamp", "light"),
    "bookshelf": ("bookshelf", "bookcase"),
    "stove": ("stove", "cooker"),
    "washing machine": ("washing machine", "washer"),
    "nightstand": ("nightstand", "bedside table"),
    "dresser": ("dresser", "chest of drawers"),
    "coffee table": ("coffee table",),
    "dining table": ("dining table", "table"),
    "desk": ("desk", "writing desk"),
    "plant": ("plant", "potted plant"),
}

#: Verb phrases by mpcat40 category; a name in ``NAME_VERBS`` overrides its category.
CATEGORY_VERBS: dict[str, tuple[str, ...]] = {
    "chair": ("sit on", "pull out", "move"),
    "sofa": ("sit on", "lie on", "fluff the cushions on"),
    "seating": ("sit on",),
    "stool": ("sit on", "move"),
    "bed": ("make", "lie on", "change the sheets on"),
    "table": ("wipe", "clean", "clear"),
    "cabinet": ("open", "close", "check"),
    "chest_of_drawers": ("open", "dust"),
    "shelving": ("dust", "tidy"),
    "appliances": ("open", "turn off", "check"),
    "lighting": ("turn off", "turn on", "dust"),
    "tv_monitor": ("turn off", "turn on"),
    "sink": ("clean", "turn off the tap at"),
    "toilet": ("clean", "flush"),
    "bathtub": ("clean", "fill"),
    "shower": ("turn off", "clean"),
    "towel": ("bring me", "fold", "hang up"),
    "mirror": ("clean", "wipe"),
    "picture": ("straighten", "look at", "dust"),
    "plant": ("water", "move"),
    "cushion": ("bring me", "fluff"),
    "curtain": ("open", "close"),
    "counter": ("wipe", "clean"),
    "fireplace": ("clean", "light"),
    "gym_equipment": ("use", "wipe down"),
    "clothes": ("fold", "bring me", "hang up"),
    "objects": ("bring me", "pick up", "move"),
    "furniture": ("move", "dust"),
    "misc": ("check", "bring me"),
}

NAME_VERBS: dict[str, tuple[str, ...]] = {
    "refrigerator": ("open", "close", "check"),
    "stove": ("turn off", "clean"),
    "oven": ("open", "turn off", "clean"),
    "microwave": ("open", "turn off"),
    "washing machine": ("open", "start", "empty"),
    "dryer": ("empty", "open"),
    "dishwasher": ("empty", "open", "start"),
    "exhaust fan": ("turn off", "turn on"),
    "ceiling fan": ("turn off", "turn on"),
}


def room_phrase(room_type: str, rng: np.random.Generator | None = None) -> str:
    """A synonym of ``room_type`` (the type itself without an rng)."""
    options = ROOM_SYNONYMS.get(room_type, (room_type,))
    return options[0] if rng is None else options[int(rng.integers(len(options)))]


def object_phrase(name: str, rng: np.random.Generator | None = None) -> str:
    """A synonym of the object name (the name itself without an rng)."""
    options = OBJECT_SYNONYMS.get(name, (name,))
    return options[0] if rng is None else options[int(rng.integers(len(options)))]


def verbs_for(name: str, category: str) -> tuple[str, ...]:
    """The verb phrases that fit an object (never empty)."""
    return NAME_VERBS.get(name) or CATEGORY_VERBS.get(category) or ("go to",)
