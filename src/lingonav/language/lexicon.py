"""Words for things: synonyms of room types and object names, and the verbs people use with
objects ("open the refrigerator", "sit on the stool"). Shared by the template speaker and the
NAV-NF rewriter.

Two verb tables: :data:`CATEGORY_VERBS` / :data:`NAME_VERBS` are the verbs the generators
*write*; :data:`VERB_FITS` / :data:`NAME_VERB_FITS` / :data:`GENERIC_VERBS` are the wider set a
reader *accepts* as fitting an object (:func:`verb_fits`, the NAV-NF rewrite audit's
verb-object compatibility check): "turn off the sofa" does not fit, "sit on the sofa",
"vacuum the sofa" and "go to the sofa" do."""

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


#: Verbs that fit any object (going to it, looking at it).
GENERIC_VERBS: tuple[str, ...] = (
    "go to", "walk to", "find", "locate", "look at", "approach", "stand by", "stand next to", "check", "inspect",
)  # fmt: skip
_POWER = ("turn on", "turn off", "switch on", "switch off", "unplug", "plug in")
_SIT = ("sit on", "sit in", "sit down on", "move", "pull out", "push in", "clean", "wipe")
_SURFACE = ("wipe", "clean", "clear", "wipe down", "put the cup on", "set", "dust", "move", "polish")
_CONTAINER = ("open", "close", "shut", "check", "empty", "dust", "clean", "wipe")

#: Verbs a reader accepts with an object of each mpcat40 category (beyond :data:`GENERIC_VERBS`
#: and the category's :data:`CATEGORY_VERBS`): the verb-object compatibility table of
#: :func:`verb_fits`.
VERB_FITS: dict[str, tuple[str, ...]] = {
    "chair": _SIT,
    "stool": _SIT,
    "seating": _SIT + ("lie on",),
    "sofa": _SIT + ("lie on", "lie down on", "vacuum", "fluff the cushions on"),
    "bed": ("lie on", "lie down on", "sit on", "make", "change the sheets on", "strip", "tidy"),
    "table": _SURFACE,
    "counter": _SURFACE,
    "cabinet": _CONTAINER + ("tidy",),
    "chest_of_drawers": _CONTAINER + ("tidy",),
    "shelving": ("dust", "tidy", "clean", "wipe", "organize", "check", "empty"),
    "furniture": ("move", "dust", "clean", "wipe", "polish", "check"),
    "appliances": _POWER + ("open", "close", "start", "stop", "empty", "clean", "wipe", "check", "use"),
    "lighting": _POWER + ("dust", "clean"),
    "tv_monitor": _POWER + ("dust", "clean", "wipe"),
    "sink": ("clean", "wipe", "scrub", "turn off the tap at", "turn on the tap at", "fill", "drain", "empty"),
    "toilet": ("clean", "flush", "scrub"),
    "bathtub": ("clean", "fill", "drain", "scrub", "empty"),
    "shower": ("turn on", "turn off", "clean", "scrub"),
    "towel": ("bring me", "fold", "hang up", "pick up", "wash", "take", "move"),
    "clothes": ("bring me", "fold", "hang up", "pick up", "wash", "put away", "take"),
    "cushion": ("bring me", "fluff", "pick up", "move", "take"),
    "curtain": ("open", "close", "draw", "pull", "wash"),
    "mirror": ("clean", "wipe", "polish"),
    "picture": ("straighten", "dust", "take down", "hang up", "clean"),
    "board_panel": ("clean", "wipe", "write on", "erase"),
    "plant": ("water", "move", "repot", "trim"),
    "fireplace": ("clean", "light", "put out"),
    "gym_equipment": ("use", "wipe down", "clean", "move"),
    "objects": ("bring me", "pick up", "move", "take", "put away", "clean"),
    "misc": ("check", "bring me", "move"),
}

#: Per-name exceptions to :data:`VERB_FITS` (added to the category's verbs).
NAME_VERB_FITS: dict[str, tuple[str, ...]] = {
    "refrigerator": ("open", "close", "check", "clean", "empty", "restock"),
    "stove": ("turn on", "turn off", "clean", "light"),
    "oven": ("open", "close", "turn on", "turn off", "clean", "preheat"),
    "exhaust fan": _POWER + ("clean",),
    "ceiling fan": _POWER + ("dust", "clean"),
    "car": ("wash", "clean", "open", "start", "check"),
    "bicycle": ("ride", "move", "clean", "check"),
    "piano": ("play", "dust", "close", "open"),
    "vase": ("bring me", "move", "fill", "dust"),
    "laundry basket": ("empty", "bring me", "pick up", "fill"),
    "trash can": ("empty", "take out", "clean"),
    "wall clock": ("check", "look at", "set", "dust", "straighten"),
}


def normalize_verb(verb: str) -> str:
    """Lower case, single spaces, a trailing "the" dropped ("Turn  Off the" -> "turn off")."""
    words = verb.lower().split()
    if words and words[-1] == "the":
        words = words[:-1]
    return " ".join(words)


def verb_fits(verb: str, name: str, category: str | None = None) -> bool | None:
    """Whether ``verb`` fits the object ``name`` (of mpcat40 ``category``, looked up in the
    priors when not given): a :data:`GENERIC_VERBS` verb, one of the category's
    :data:`VERB_FITS` or :data:`CATEGORY_VERBS`, or one of the name's :data:`NAME_VERB_FITS` or
    :data:`NAME_VERBS`. A name outside the priors takes its category from its own name when it
    is a category ("stool") or from its head noun when every prior name ending in it has one
    category ("lamp": lighting). ``None`` when the object is still unknown: not judged."""
    from lingonav.world.priors import OBJECTS

    v = normalize_verb(verb)
    if v in GENERIC_VERBS:
        return True
    n = name.strip().lower()
    canonical = next((k for k, syns in OBJECT_SYNONYMS.items() if n in syns), n)
    cat = category or (OBJECTS[canonical].category if canonical in OBJECTS else None)
    if cat is None and canonical in VERB_FITS:
        cat = canonical  # a category's own name ("stool", "sofa")
    if cat is None and canonical.split():
        # an unknown name: the category its head noun has in every prior name ending with it ("lamp" -> lighting)
        head = canonical.split()[-1]
        cats = {o.category for k, o in OBJECTS.items() if k.split()[-1] == head}
        cat = cats.pop() if len(cats) == 1 else None
    named = NAME_VERB_FITS.get(canonical, ()) + NAME_VERBS.get(canonical, ())
    if cat is None and not named:
        return None
    allowed = set(named) | set(VERB_FITS.get(cat or "", ())) | set(CATEGORY_VERBS.get(cat or "", ()))
    return v in allowed
