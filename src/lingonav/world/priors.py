"""Priors of the procedural house generator, kept as plain data.

Everything the generator "knows" about houses lives here as tables, so that the statistics a
learner could discover from generated houses (refrigerators are in kitchens, ensuite
bathrooms open off bedrooms, the garage is reached through the laundry room) can be read,
tested and changed in one place:

- :data:`OBJECTS`: about a hundred fine object names, each with its mpcat40 category
  (:data:`lingonav.world.vocab.MPCAT40`), a typical box size, a colour family and how it is
  mounted (standing on the floor, hung on a wall, on the ceiling, resting on a surface, or
  lying flat on the floor).
- :data:`ROOM_OBJECTS`: per room type, which object names appear, with what probability and
  how many; :data:`OUTLIER_RATE` of the objects are moved to a random other room.
- :data:`ROOM_WIDTHS`, :data:`SUB_ROOMS`, :data:`DOOR_PRIORS`, :data:`ADJACENT_PAIRS`: the
  room adjacency priors the layout follows.
- :func:`room_program`: which rooms a house of ``n`` rooms has.

Sizes are metres; an object's ``size`` is ``(width along the wall it stands against, depth
away from that wall, height)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lingonav.world.vocab import MPCAT40, ROOM_TYPES

#: How an object is mounted.
#:   ``wall``    stands on the floor with its back against a wall (blocks floor cells),
#:   ``free``    stands on the floor away from the walls, with a walkway around it (blocks),
#:   ``beside``  stands on the floor next to a table / desk / bed of the room (blocks),
#:   ``surface`` rests on top of a counter, table, cabinet or chest of drawers (no floor cells),
#:   ``hung``    hangs on a wall at :attr:`ObjectPrior.elevation` (no floor cells),
#:   ``ceiling`` hangs from the ceiling (no floor cells),
#:   ``flat``    lies on the floor, too low to block walking (rugs, mats; no floor cells).
MOUNTS: tuple[str, ...] = ("wall", "free", "beside", "surface", "hung", "ceiling", "flat")
#: Mounts whose footprint is marked OBJECT in the occupancy grid.
BLOCKING_MOUNTS: frozenset[str] = frozenset({"wall", "free", "beside"})
#: Categories that can carry ``surface`` objects or have ``beside`` objects next to them.
SUPPORT_CATEGORIES: frozenset[str] = frozenset(
    {"counter", "table", "cabinet", "chest_of_drawers", "furniture", "shelving"}
)
BESIDE_CATEGORIES: frozenset[str] = frozenset({"table", "bed", "counter"})
#: Surface objects that rest on something other than :data:`SUPPORT_CATEGORIES`.
SURFACE_SUPPORTS: dict[str, frozenset[str]] = {
    "pillow": frozenset({"bed"}),
    "cushion": frozenset({"sofa", "chair", "seating"}),
}


@dataclass(frozen=True)
class ObjectPrior:
    """What one fine object name is.

    Attributes:
        name: fine name ("refrigerator").
        category: its mpcat40 category ("appliances").
        size: typical ``(width, depth, height)`` in metres.
        color: colour family (a key of :data:`COLOR_FAMILIES`).
        mount: one of :data:`MOUNTS`.
        elevation: height of the box bottom above the floor for ``hung`` objects (metres).
    """

    name: str
    category: str
    size: tuple[float, float, float]
    color: str
    mount: str
    elevation: float = 0.0


#: Base RGB of each colour family; objects get the base plus a small seeded jitter.
COLOR_FAMILIES: dict[str, tuple[int, int, int]] = {
    "white": (236, 236, 232),
    "cream": (230, 220, 195),
    "beige": (205, 185, 150),
    "gray": (140, 140, 145),
    "dark_gray": (70, 72, 78),
    "black": (30, 30, 32),
    "metal": (175, 180, 185),
    "wood": (160, 115, 70),
    "dark_wood": (95, 60, 35),
    "brown": (120, 80, 50),
    "red": (180, 50, 45),
    "blue": (60, 90, 160),
    "green": (70, 130, 70),
    "yellow": (225, 190, 70),
    "fabric": (150, 120, 110),
    "glass": (190, 215, 225),
    "colorful": (190, 110, 150),
}

_O = ObjectPrior
#: The fine object vocabulary, keyed by name.
OBJECTS: dict[str, ObjectPrior] = {
    o.name: o
    for o in (
        # --- kitchen -------------------------------------------------------------------
        _O("refrigerator", "appliances", (0.8, 0.7, 1.8), "metal", "wall"),
        _O("stove", "appliances", (0.76, 0.65, 0.9), "metal", "wall"),
        _O("oven", "appliances", (0.6, 0.6, 0.9), "black", "wall"),
        _O("microwave", "appliances", (0.5, 0.38, 0.3), "black", "surface"),
        _O("dishwasher", "appliances", (0.6, 0.6, 0.85), "metal", "wall"),
        _O("kitchen counter", "counter", (1.6, 0.62, 0.9), "white", "wall"),
        _O("kitchen island", "counter", (1.8, 0.9, 0.9), "wood", "free"),
        _O("kitchen cabinet", "cabinet", (0.9, 0.6, 0.9), "wood", "wall"),
        _O("kitchen sink", "sink", (0.8, 0.6, 0.9), "metal", "wall"),
        _O("toaster", "appliances", (0.3, 0.2, 0.2), "metal", "surface"),
        _O("coffee maker", "appliances", (0.25, 0.3, 0.35), "black", "surface"),
        _O("kettle", "appliances", (0.22, 0.18, 0.25), "metal", "surface"),
        _O("range hood", "appliances", (0.76, 0.5, 0.4), "metal", "hung", 1.6),
        _O("pantry shelf", "shelving", (0.9, 0.4, 2.0), "white", "wall"),
        _O("trash can", "objects", (0.35, 0.35, 0.6), "gray", "wall"),
        _O("fruit bowl", "objects", (0.3, 0.3, 0.12), "colorful", "surface"),
        _O("bar stool", "stool", (0.4, 0.4, 0.75), "dark_wood", "beside"),
        # --- dining ----------------------------------------------------------------------
        _O("dining table", "table", (1.6, 0.9, 0.75), "wood", "free"),
        _O("dining chair", "chair", (0.45, 0.5, 0.9), "wood", "beside"),
        _O("sideboard", "cabinet", (1.5, 0.45, 0.85), "dark_wood", "wall"),
        _O("china cabinet", "cabinet", (1.0, 0.45, 1.9), "dark_wood", "wall"),
        _O("chandelier", "lighting", (0.7, 0.7, 0.6), "glass", "ceiling"),
        _O("vase", "objects", (0.2, 0.2, 0.35), "glass", "surface"),
        # --- living / family / tv rooms ------------------------------------------------
        _O("sofa", "sofa", (2.1, 0.9, 0.85), "fabric", "wall"),
        _O("loveseat", "sofa", (1.5, 0.85, 0.85), "fabric", "wall"),
        _O("sectional sofa", "sofa", (2.6, 1.0, 0.85), "gray", "wall"),
        _O("armchair", "chair", (0.85, 0.85, 0.95), "fabric", "wall"),
        _O("recliner", "chair", (0.9, 0.95, 1.0), "brown", "wall"),
        _O("coffee table", "table", (1.1, 0.6, 0.45), "wood", "free"),
        _O("side table", "table", (0.5, 0.5, 0.55), "wood", "wall"),
        _O("tv", "tv_monitor", (1.2, 0.08, 0.7), "black", "hung", 1.0),
        _O("tv stand", "furniture", (1.5, 0.45, 0.55), "dark_wood", "wall"),
        _O("bookshelf", "shelving", (0.9, 0.35, 1.9), "wood", "wall"),
        _O("fireplace", "fireplace", (1.5, 0.5, 1.1), "gray", "wall"),
        _O("floor lamp", "lighting", (0.4, 0.4, 1.6), "black", "wall"),
        _O("table lamp", "lighting", (0.3, 0.3, 0.5), "cream", "surface"),
        _O("ceiling light", "lighting", (0.5, 0.5, 0.15), "white", "ceiling"),
        _O("rug", "objects", (2.0, 1.5, 0.01), "colorful", "flat"),
        _O("cushion", "cushion", (0.45, 0.45, 0.15), "colorful", "surface"),
        _O("curtain", "curtain", (1.4, 0.1, 2.1), "beige", "hung", 0.2),
        _O("potted plant", "plant", (0.45, 0.45, 1.1), "green", "wall"),
        _O("picture", "picture", (0.8, 0.04, 0.6), "colorful", "hung", 1.3),
        _O("wall clock", "objects", (0.35, 0.05, 0.35), "black", "hung", 1.9),
        _O("piano", "furniture", (1.5, 0.6, 1.2), "black", "wall"),
        _O("ottoman", "seating", (0.6, 0.6, 0.45), "fabric", "free"),
        _O("speaker", "objects", (0.3, 0.3, 1.0), "black", "wall"),
        _O("bean bag", "seating", (0.9, 0.9, 0.7), "red", "wall"),
        _O("toy box", "objects", (0.8, 0.45, 0.5), "colorful", "wall"),
        _O("projector screen", "board_panel", (2.0, 0.05, 1.3), "white", "hung", 0.9),
        # --- bedrooms --------------------------------------------------------------------
        _O("bed", "bed", (1.6, 2.05, 0.6), "white", "wall"),
        _O("single bed", "bed", (1.0, 2.0, 0.55), "blue", "wall"),
        _O("crib", "bed", (0.75, 1.3, 1.0), "white", "wall"),
        _O("nightstand", "chest_of_drawers", (0.5, 0.45, 0.55), "wood", "wall"),
        _O("dresser", "chest_of_drawers", (1.2, 0.5, 0.85), "wood", "wall"),
        _O("wardrobe", "furniture", (1.2, 0.6, 2.0), "wood", "wall"),
        _O("pillow", "cushion", (0.6, 0.4, 0.15), "white", "surface"),
        _O("desk", "table", (1.2, 0.6, 0.75), "wood", "wall"),
        _O("office chair", "chair", (0.6, 0.6, 1.0), "black", "beside"),
        _O("laundry basket", "objects", (0.5, 0.4, 0.55), "beige", "wall"),
        _O("vanity table", "table", (1.0, 0.45, 0.75), "white", "wall"),
        _O("full-length mirror", "mirror", (0.5, 0.05, 1.5), "glass", "hung", 0.3),
        # --- bathrooms / toilets ---------------------------------------------------------
        _O("toilet", "toilet", (0.4, 0.7, 0.8), "white", "wall"),
        _O("bathroom sink", "sink", (0.6, 0.48, 0.85), "white", "wall"),
        _O("bathroom vanity", "cabinet", (1.0, 0.55, 0.85), "white", "wall"),
        _O("bathtub", "bathtub", (1.7, 0.75, 0.55), "white", "wall"),
        _O("shower", "shower", (0.9, 0.9, 2.1), "glass", "wall"),
        _O("towel", "towel", (0.5, 0.06, 0.8), "colorful", "hung", 0.8),
        _O("bath mat", "objects", (0.8, 0.5, 0.01), "blue", "flat"),
        _O("mirror", "mirror", (0.7, 0.04, 0.9), "glass", "hung", 1.2),
        _O("medicine cabinet", "cabinet", (0.6, 0.15, 0.7), "white", "hung", 1.3),
        _O("shower curtain", "curtain", (1.6, 0.05, 1.8), "white", "hung", 0.3),
        _O("towel rack", "towel", (0.6, 0.2, 0.9), "metal", "wall"),
        _O("bathroom scale", "objects", (0.3, 0.3, 0.05), "white", "flat"),
        _O("toilet paper", "objects", (0.12, 0.12, 0.12), "white", "hung", 0.7),
        # --- closets / entry --------------------------------------------------------------
        _O("clothes", "clothes", (1.2, 0.55, 1.2), "colorful", "wall"),
        _O("shoe rack", "shelving", (0.8, 0.35, 0.6), "wood", "wall"),
        _O("closet shelf", "shelving", (1.0, 0.45, 1.9), "white", "wall"),
        _O("storage box", "objects", (0.6, 0.4, 0.35), "beige", "wall"),
        _O("coat", "clothes", (0.5, 0.3, 1.0), "dark_gray", "hung", 0.7),
        _O("coat rack", "furniture", (0.5, 0.5, 1.8), "dark_wood", "wall"),
        _O("entry bench", "seating", (1.1, 0.4, 0.45), "wood", "wall"),
        _O("console table", "table", (1.1, 0.35, 0.8), "dark_wood", "wall"),
        _O("umbrella stand", "objects", (0.25, 0.25, 0.6), "black", "wall"),
        _O("doormat", "objects", (0.8, 0.5, 0.01), "brown", "flat"),
        _O("runner rug", "objects", (2.0, 0.7, 0.01), "red", "flat"),
        _O("smoke detector", "objects", (0.12, 0.12, 0.05), "white", "ceiling"),
        # --- office / library -------------------------------------------------------------
        _O("computer monitor", "tv_monitor", (0.55, 0.2, 0.4), "black", "surface"),
        _O("laptop", "objects", (0.35, 0.25, 0.03), "gray", "surface"),
        _O("filing cabinet", "cabinet", (0.45, 0.6, 1.0), "gray", "wall"),
        _O("printer", "appliances", (0.45, 0.4, 0.3), "white", "surface"),
        _O("whiteboard", "board_panel", (1.5, 0.05, 1.0), "white", "hung", 0.9),
        _O("desk lamp", "lighting", (0.2, 0.2, 0.45), "black", "surface"),
        _O("reading lamp", "lighting", (0.35, 0.35, 1.5), "metal", "wall"),
        _O("globe", "objects", (0.4, 0.4, 0.5), "blue", "surface"),
        _O("reading table", "table", (1.4, 0.8, 0.75), "dark_wood", "free"),
        _O("library ladder", "furniture", (0.5, 0.4, 2.2), "wood", "wall"),
        # --- laundry / utility / garage ---------------------------------------------------
        _O("washing machine", "appliances", (0.6, 0.6, 0.85), "white", "wall"),
        _O("dryer", "appliances", (0.6, 0.6, 0.85), "white", "wall"),
        _O("laundry sink", "sink", (0.6, 0.55, 0.9), "white", "wall"),
        _O("ironing board", "objects", (1.2, 0.35, 0.9), "metal", "wall"),
        _O("utility shelf", "shelving", (1.0, 0.45, 1.8), "metal", "wall"),
        _O("water heater", "appliances", (0.6, 0.6, 1.5), "white", "wall"),
        _O("furnace", "appliances", (0.7, 0.7, 1.4), "metal", "wall"),
        _O("vacuum cleaner", "appliances", (0.35, 0.35, 1.1), "red", "wall"),
        _O("tool cabinet", "cabinet", (1.0, 0.5, 1.2), "red", "wall"),
        _O("workbench", "table", (1.8, 0.7, 0.9), "wood", "wall"),
        _O("car", "objects", (1.8, 4.4, 1.5), "blue", "free"),
        _O("bicycle", "objects", (1.7, 0.5, 1.0), "green", "wall"),
        _O("lawn mower", "objects", (0.6, 1.2, 1.0), "red", "wall"),
        _O("chest freezer", "appliances", (1.1, 0.7, 0.85), "white", "wall"),
        _O("storage shelf", "shelving", (1.2, 0.5, 1.9), "metal", "wall"),
        # --- gym / rec room / bar / spa ---------------------------------------------------
        _O("treadmill", "gym_equipment", (0.8, 1.9, 1.4), "black", "wall"),
        _O("exercise bike", "gym_equipment", (0.6, 1.2, 1.2), "black", "wall"),
        _O("dumbbells", "gym_equipment", (0.6, 0.3, 0.8), "metal", "wall"),
        _O("weight bench", "gym_equipment", (0.5, 1.3, 0.5), "black", "free"),
        _O("rowing machine", "gym_equipment", (0.55, 2.2, 0.5), "black", "wall"),
        _O("yoga mat", "gym_equipment", (0.6, 1.8, 0.01), "green", "flat"),
        _O("pool table", "table", (2.4, 1.4, 0.8), "green", "free"),
        _O("ping pong table", "table", (2.7, 1.5, 0.76), "blue", "free"),
        _O("arcade machine", "furniture", (0.7, 0.8, 1.8), "colorful", "wall"),
        _O("dartboard", "objects", (0.45, 0.05, 0.45), "red", "hung", 1.5),
        _O("bar counter", "counter", (2.0, 0.6, 1.05), "dark_wood", "wall"),
        _O("wine rack", "shelving", (0.8, 0.35, 1.2), "dark_wood", "wall"),
        _O("mini fridge", "appliances", (0.5, 0.5, 0.85), "black", "wall"),
        _O("sauna bench", "seating", (1.8, 0.6, 0.45), "wood", "wall"),
        _O("hot tub", "bathtub", (1.8, 1.8, 0.9), "blue", "wall"),
        # --- outdoor (porch, balcony) -----------------------------------------------------
        _O("outdoor chair", "chair", (0.6, 0.6, 0.85), "metal", "wall"),
        _O("outdoor table", "table", (0.8, 0.8, 0.72), "metal", "free"),
        _O("grill", "appliances", (1.1, 0.6, 1.1), "black", "wall"),
        _O("porch swing", "seating", (1.4, 0.6, 0.8), "wood", "wall"),
        _O("planter", "plant", (0.6, 0.4, 0.7), "green", "wall"),
    )
}
del _O

#: Per room type: ``(object name, probability of appearing, (min count, max count))``.
ROOM_OBJECTS: dict[str, tuple[tuple[str, float, tuple[int, int]], ...]] = {
    "kitchen": (
        ("refrigerator", 0.97, (1, 1)), ("stove", 0.9, (1, 1)), ("kitchen counter", 0.95, (1, 2)),
        ("kitchen sink", 0.95, (1, 1)), ("microwave", 0.75, (1, 1)), ("dishwasher", 0.6, (1, 1)),
        ("oven", 0.35, (1, 1)), ("kitchen cabinet", 0.7, (1, 2)), ("kitchen island", 0.3, (1, 1)),
        ("toaster", 0.4, (1, 1)), ("coffee maker", 0.5, (1, 1)), ("kettle", 0.3, (1, 1)),
        ("range hood", 0.5, (1, 1)), ("trash can", 0.6, (1, 1)), ("fruit bowl", 0.3, (1, 1)),
        ("bar stool", 0.25, (1, 3)), ("pantry shelf", 0.2, (1, 1)), ("ceiling light", 0.6, (1, 2)),
    ),
    "dining room": (
        ("dining table", 0.97, (1, 1)), ("dining chair", 0.95, (2, 6)), ("sideboard", 0.4, (1, 1)),
        ("china cabinet", 0.3, (1, 1)), ("chandelier", 0.7, (1, 1)), ("picture", 0.6, (1, 2)),
        ("vase", 0.35, (1, 1)), ("potted plant", 0.3, (1, 1)), ("curtain", 0.4, (1, 2)),
        ("rug", 0.3, (1, 1)),
    ),
    "living room": (
        ("sofa", 0.9, (1, 1)), ("armchair", 0.7, (1, 2)), ("coffee table", 0.8, (1, 1)),
        ("tv", 0.7, (1, 1)), ("tv stand", 0.5, (1, 1)), ("side table", 0.5, (1, 2)),
        ("floor lamp", 0.45, (1, 1)), ("table lamp", 0.4, (1, 2)), ("bookshelf", 0.4, (1, 2)),
        ("fireplace", 0.3, (1, 1)), ("rug", 0.6, (1, 1)), ("cushion", 0.6, (1, 3)),
        ("curtain", 0.6, (1, 2)), ("potted plant", 0.5, (1, 2)), ("picture", 0.8, (1, 3)),
        ("piano", 0.1, (1, 1)), ("loveseat", 0.3, (1, 1)), ("ottoman", 0.2, (1, 1)),
        ("wall clock", 0.3, (1, 1)), ("ceiling light", 0.5, (1, 2)), ("speaker", 0.2, (1, 2)),
    ),
    "family room": (
        ("sectional sofa", 0.6, (1, 1)), ("sofa", 0.4, (1, 1)), ("armchair", 0.5, (1, 2)),
        ("coffee table", 0.7, (1, 1)), ("tv", 0.8, (1, 1)), ("tv stand", 0.6, (1, 1)),
        ("toy box", 0.4, (1, 1)), ("bean bag", 0.3, (1, 2)), ("rug", 0.5, (1, 1)),
        ("picture", 0.6, (1, 2)), ("bookshelf", 0.4, (1, 1)), ("floor lamp", 0.4, (1, 1)),
        ("cushion", 0.5, (1, 3)), ("ceiling light", 0.5, (1, 1)),
    ),
    "tv room": (
        ("tv", 0.9, (1, 1)), ("projector screen", 0.3, (1, 1)), ("recliner", 0.8, (2, 4)),
        ("sofa", 0.5, (1, 1)), ("speaker", 0.6, (2, 4)), ("tv stand", 0.6, (1, 1)),
        ("coffee table", 0.4, (1, 1)), ("ceiling light", 0.4, (1, 1)), ("rug", 0.3, (1, 1)),
    ),
    "lounge": (
        ("armchair", 0.9, (2, 3)), ("sofa", 0.6, (1, 1)), ("coffee table", 0.7, (1, 1)),
        ("floor lamp", 0.6, (1, 1)), ("bookshelf", 0.4, (1, 1)), ("picture", 0.6, (1, 2)),
        ("potted plant", 0.5, (1, 1)), ("rug", 0.4, (1, 1)),
    ),
    "bedroom": (
        ("bed", 0.85, (1, 1)), ("single bed", 0.12, (1, 2)), ("crib", 0.06, (1, 1)),
        ("nightstand", 0.85, (1, 2)), ("dresser", 0.6, (1, 1)), ("wardrobe", 0.5, (1, 1)),
        ("table lamp", 0.7, (1, 2)), ("pillow", 0.8, (2, 4)), ("desk", 0.25, (1, 1)),
        ("office chair", 0.2, (1, 1)), ("full-length mirror", 0.3, (1, 1)), ("curtain", 0.7, (1, 2)),
        ("picture", 0.6, (1, 2)), ("ceiling light", 0.7, (1, 1)), ("rug", 0.3, (1, 1)),
        ("laundry basket", 0.3, (1, 1)), ("vanity table", 0.15, (1, 1)), ("tv", 0.2, (1, 1)),
        ("armchair", 0.15, (1, 1)),
    ),
    "bathroom": (
        ("toilet", 0.97, (1, 1)), ("bathroom sink", 0.8, (1, 2)), ("bathroom vanity", 0.4, (1, 1)),
        ("bathtub", 0.55, (1, 1)), ("shower", 0.6, (1, 1)), ("towel", 0.9, (1, 3)),
        ("mirror", 0.9, (1, 1)), ("bath mat", 0.6, (1, 1)), ("medicine cabinet", 0.3, (1, 1)),
        ("shower curtain", 0.3, (1, 1)), ("towel rack", 0.3, (1, 1)), ("bathroom scale", 0.2, (1, 1)),
        ("toilet paper", 0.8, (1, 1)), ("ceiling light", 0.6, (1, 1)),
    ),
    "toilet": (
        ("toilet", 0.99, (1, 1)), ("bathroom sink", 0.7, (1, 1)), ("mirror", 0.6, (1, 1)),
        ("towel", 0.6, (1, 1)), ("toilet paper", 0.9, (1, 1)), ("trash can", 0.3, (1, 1)),
    ),
    "closet": (
        ("clothes", 0.9, (1, 2)), ("shoe rack", 0.6, (1, 1)), ("closet shelf", 0.6, (1, 1)),
        ("storage box", 0.5, (1, 2)), ("coat", 0.3, (1, 2)), ("laundry basket", 0.2, (1, 1)),
        ("ceiling light", 0.4, (1, 1)),
    ),
    "entryway": (
        ("shoe rack", 0.7, (1, 1)), ("coat rack", 0.6, (1, 1)), ("entry bench", 0.4, (1, 1)),
        ("console table", 0.4, (1, 1)), ("mirror", 0.5, (1, 1)), ("umbrella stand", 0.4, (1, 1)),
        ("doormat", 0.8, (1, 1)), ("coat", 0.4, (1, 3)), ("chandelier", 0.2, (1, 1)),
        ("ceiling light", 0.6, (1, 1)), ("picture", 0.3, (1, 1)),
    ),
    "hallway": (
        ("picture", 0.7, (1, 4)), ("runner rug", 0.4, (1, 1)), ("console table", 0.25, (1, 1)),
        ("potted plant", 0.3, (1, 1)), ("ceiling light", 0.8, (1, 3)), ("smoke detector", 0.6, (1, 1)),
    ),
    "office": (
        ("desk", 0.95, (1, 1)), ("office chair", 0.9, (1, 1)), ("computer monitor", 0.8, (1, 2)),
        ("laptop", 0.4, (1, 1)), ("filing cabinet", 0.5, (1, 1)), ("bookshelf", 0.7, (1, 2)),
        ("printer", 0.4, (1, 1)), ("whiteboard", 0.25, (1, 1)), ("desk lamp", 0.6, (1, 1)),
        ("potted plant", 0.3, (1, 1)), ("armchair", 0.2, (1, 1)), ("ceiling light", 0.6, (1, 1)),
    ),
    "library": (
        ("bookshelf", 0.99, (2, 5)), ("reading table", 0.5, (1, 1)), ("armchair", 0.8, (1, 2)),
        ("reading lamp", 0.7, (1, 2)), ("globe", 0.3, (1, 1)), ("library ladder", 0.3, (1, 1)),
        ("desk", 0.3, (1, 1)), ("rug", 0.4, (1, 1)), ("chandelier", 0.3, (1, 1)),
    ),
    "laundry room": (
        ("washing machine", 0.95, (1, 1)), ("dryer", 0.85, (1, 1)), ("laundry sink", 0.4, (1, 1)),
        ("ironing board", 0.4, (1, 1)), ("laundry basket", 0.7, (1, 2)), ("utility shelf", 0.5, (1, 1)),
        ("kitchen cabinet", 0.2, (1, 1)), ("coat", 0.3, (1, 2)), ("shoe rack", 0.3, (1, 1)),
        ("ceiling light", 0.5, (1, 1)),
    ),
    "utility room": (
        ("water heater", 0.8, (1, 1)), ("furnace", 0.6, (1, 1)), ("tool cabinet", 0.4, (1, 1)),
        ("utility shelf", 0.6, (1, 2)), ("vacuum cleaner", 0.4, (1, 1)), ("storage box", 0.5, (1, 3)),
        ("ceiling light", 0.5, (1, 1)),
    ),
    "garage": (
        ("car", 0.6, (1, 1)), ("workbench", 0.6, (1, 1)), ("tool cabinet", 0.5, (1, 1)),
        ("storage shelf", 0.7, (1, 2)), ("bicycle", 0.4, (1, 2)), ("lawn mower", 0.3, (1, 1)),
        ("chest freezer", 0.25, (1, 1)), ("trash can", 0.5, (1, 2)), ("storage box", 0.5, (1, 3)),
        ("refrigerator", 0.08, (1, 1)), ("ceiling light", 0.6, (1, 2)),
    ),
    "gym": (
        ("treadmill", 0.7, (1, 1)), ("exercise bike", 0.6, (1, 1)), ("dumbbells", 0.8, (1, 1)),
        ("weight bench", 0.5, (1, 1)), ("rowing machine", 0.3, (1, 1)), ("yoga mat", 0.5, (1, 2)),
        ("mirror", 0.6, (1, 2)), ("speaker", 0.3, (1, 1)), ("ceiling light", 0.5, (1, 1)),
    ),
    "rec room": (
        ("pool table", 0.6, (1, 1)), ("ping pong table", 0.3, (1, 1)), ("arcade machine", 0.4, (1, 2)),
        ("dartboard", 0.5, (1, 1)), ("bar stool", 0.4, (1, 3)), ("sofa", 0.5, (1, 1)),
        ("tv", 0.5, (1, 1)), ("ceiling light", 0.6, (1, 2)),
    ),
    "bar": (
        ("bar counter", 0.95, (1, 1)), ("bar stool", 0.9, (2, 4)), ("wine rack", 0.7, (1, 2)),
        ("mini fridge", 0.6, (1, 1)), ("tv", 0.3, (1, 1)), ("picture", 0.4, (1, 2)),
        ("ceiling light", 0.6, (1, 2)),
    ),
    "spa": (
        ("sauna bench", 0.8, (1, 2)), ("hot tub", 0.5, (1, 1)), ("shower", 0.6, (1, 1)),
        ("towel", 0.9, (1, 3)), ("potted plant", 0.3, (1, 1)), ("ceiling light", 0.4, (1, 1)),
    ),
    "porch": (
        ("outdoor chair", 0.7, (1, 3)), ("outdoor table", 0.4, (1, 1)), ("porch swing", 0.3, (1, 1)),
        ("planter", 0.7, (1, 3)), ("doormat", 0.6, (1, 1)), ("grill", 0.2, (1, 1)),
    ),
    "balcony": (
        ("outdoor chair", 0.8, (1, 2)), ("outdoor table", 0.5, (1, 1)), ("planter", 0.7, (1, 3)),
        ("grill", 0.15, (1, 1)),
    ),
    "other room": (
        ("storage box", 0.6, (1, 4)), ("storage shelf", 0.4, (1, 1)), ("desk", 0.3, (1, 1)),
        ("armchair", 0.3, (1, 1)), ("ceiling light", 0.6, (1, 1)), ("picture", 0.3, (1, 1)),
    ),
}  # fmt: skip

#: Fraction of objects placed in a random other room (the priors' noise).
OUTLIER_RATE = 0.03

#: Interior width range (metres, measured along the circulation spine) of a room of each type.
#: The depth of a room is the depth of the strip of rooms it stands in.
ROOM_WIDTHS: dict[str, tuple[float, float]] = {
    "bedroom": (3.0, 4.2),
    "bathroom": (2.1, 2.9),
    "kitchen": (3.0, 4.4),
    "living room": (4.0, 5.6),
    "dining room": (3.0, 4.2),
    "entryway": (2.0, 2.8),
    "hallway": (1.2, 1.6),  # the spine's width across its length
    "office": (2.6, 3.4),
    "laundry room": (2.0, 2.6),
    "garage": (3.4, 6.0),
    "tv room": (3.2, 4.2),
    "family room": (3.6, 5.0),
    "gym": (3.0, 4.0),
    "library": (3.0, 4.2),
    "toilet": (1.4, 1.8),
    "utility room": (1.6, 2.4),
    "rec room": (3.6, 5.0),
    "lounge": (3.0, 4.2),
    "bar": (2.6, 3.4),
    "spa": (2.4, 3.2),
    "other room": (2.4, 3.4),
    "closet": (1.3, 1.9),  # as a sub-room: the width of its column
    "porch": (2.4, 4.0),  # outdoor rooms: width along the outer wall ...
    "balcony": (2.2, 3.6),
}
#: Depth range (metres, away from the house) of the outdoor rooms built onto an outer wall.
OUTDOOR_DEPTHS: dict[str, tuple[float, float]] = {"porch": (1.6, 2.4), "balcony": (1.2, 1.8)}
#: Width of the living room when it is itself the spine of a small house (no hallway).
LIVING_SPINE_WIDTH: tuple[float, float] = (3.4, 4.4)
#: Depth range of a strip of rooms on either side of a spine.
STRIP_DEPTH: tuple[float, float] = (3.3, 4.8)

#: Sub-rooms: carved off their parent and entered only from it.
SUB_ROOMS: dict[str, tuple[str, ...]] = {"bedroom": ("bathroom", "closet")}
#: Outdoor rooms: built onto an outer wall of one of these parents (in order of preference)
#: and entered only from it. The porch is where the front door is.
OUTDOOR_PARENTS: dict[str, tuple[str, ...]] = {
    "porch": ("entryway", "living room"),
    "balcony": ("living room", "bedroom", "family room", "dining room", "lounge", "office"),
}
#: Pairs that always stand side by side in the same strip and are always joined by a door
#: (first the room that lies nearer the front door): the entryway opens into the living room,
#: the kitchen opens to the dining room, and the garage is entered through the laundry room
#: (or mudroom) that lies between it and the house.
ADJACENT_PAIRS: tuple[tuple[str, str], ...] = (
    ("entryway", "living room"),
    ("dining room", "kitchen"),
    ("laundry room", "garage"),
)
#: Probability that a room of each type has a door onto the spine (hallway) it stands on.
#: The garage is reached only through the laundry room; a kitchen that opens to a dining room
#: has its own hallway door only sometimes.
SPINE_DOOR: dict[str, float] = {"garage": 0.0, "kitchen": 0.5}
#: Probability of a door between two rooms of these types when they share a wall (beyond the
#: doors the layout always makes).
DOOR_PRIORS: dict[frozenset[str], float] = {
    frozenset(p): v
    for p, v in (
        (("living room", "dining room"), 0.6),
        (("living room", "family room"), 0.4),
        (("living room", "tv room"), 0.3),
        (("living room", "kitchen"), 0.4),
        (("kitchen", "family room"), 0.4),
        (("kitchen", "laundry room"), 0.3),
        (("kitchen", "bar"), 0.4),
        (("office", "library"), 0.4),
        (("bedroom", "bathroom"), 0.1),
        (("gym", "spa"), 0.5),
        (("rec room", "bar"), 0.5),
        (("family room", "rec room"), 0.3),
        (("entryway", "office"), 0.2),
        (("laundry room", "utility room"), 0.4),
    )
}
#: Door widths (metres): ordinary doors, wide openings (kitchen to dining room, hallway to
#: hallway, front door) and sub-room doors.
DOOR_WIDTHS: dict[str, tuple[float, float]] = {
    "door": (0.8, 1.0),
    "opening": (1.0, 1.2),
    "sub": (0.8, 0.9),
}

#: Room types a second hallway (the bedroom wing of a big house) collects first.
PRIVATE_WING: tuple[str, ...] = ("bedroom", "office", "library", "gym", "spa", "bathroom")

#: Optional room types added once the essentials are in:
#: ``(type, weight, most per house, fewest rooms in the house)``.
OPTIONAL_ROOMS: tuple[tuple[str, float, int, int], ...] = (
    ("closet", 3.0, 5, 5),
    ("laundry room", 2.0, 1, 6),
    ("garage", 2.5, 1, 7),
    ("office", 2.0, 2, 6),
    ("bathroom", 1.2, 4, 7),
    ("bedroom", 1.0, 5, 7),
    ("family room", 1.2, 1, 9),
    ("tv room", 1.0, 1, 9),
    ("porch", 1.2, 1, 7),
    ("toilet", 1.0, 1, 8),
    ("utility room", 0.8, 1, 9),
    ("gym", 0.8, 1, 10),
    ("balcony", 0.6, 1, 8),
    ("library", 0.6, 1, 11),
    ("rec room", 0.6, 1, 11),
    ("lounge", 0.4, 1, 12),
    ("bar", 0.3, 1, 12),
    ("spa", 0.3, 1, 13),
    ("other room", 0.3, 2, 9),
)

#: Smallest and largest number of rooms :func:`room_program` accepts.
MIN_ROOMS = 3
MAX_ROOMS = 32
#: From this many rooms on, a house has a second hallway (a bedroom wing: L or T plan).
TWO_WING_ROOMS = 14


@dataclass
class PlannedRoom:
    """One room of a house program.

    Attributes:
        type: room type (from :data:`lingonav.world.vocab.ROOM_TYPES`).
        parent: for a sub-room (ensuite bathroom, closet), the program index of the bedroom it
            is carved from; ``None`` otherwise.
        spine: ``True`` for a circulation spine (hallway, or the living room of a small house).
    """

    type: str
    parent: int | None = None
    spine: bool = False


def bedroom_count(n_rooms: int, rng: np.random.Generator) -> int:
    """Number of bedrooms a house of ``n_rooms`` rooms aims for (1-5; none for 3 rooms)."""
    if n_rooms <= 3:
        return 0
    if n_rooms <= 5:
        return 1
    return int(np.clip(round(n_rooms / 4.0 + rng.uniform(-0.5, 0.5)), 1, 5))


def room_program(n_rooms: int, rng: np.random.Generator) -> list[PlannedRoom]:
    """The rooms of a house with exactly ``n_rooms`` rooms.

    Essentials first, in this order, while rooms remain: living room, kitchen, a bathroom, a
    bedroom, a hallway (from 5 rooms; smaller houses circulate through the living room), an
    entryway (from 6 rooms, usually), a dining room (usually, from 6), a second hallway (from
    :data:`TWO_WING_ROOMS`); of the rooms left, 20-45% are kept for optional rooms and the
    others go to more bedrooms (:func:`bedroom_count`) and bathrooms (``bedrooms // 2 + 1`` in
    all, the second one usually the master bedroom's ensuite); the rest is drawn from
    :data:`OPTIONAL_ROOMS` by weight (closets and further bathrooms become
    sub-rooms of bedrooms that lack one; a garage brings a laundry room with it).
    """
    if not MIN_ROOMS <= n_rooms <= MAX_ROOMS:
        raise ValueError(f"n_rooms must be in {MIN_ROOMS}..{MAX_ROOMS}, got {n_rooms}")
    plan: list[PlannedRoom] = []

    def free() -> int:
        return n_rooms - len(plan)

    def count(t: str) -> int:
        return sum(1 for p in plan if p.type == t)

    def add(t: str, parent: int | None = None, spine: bool = False) -> bool:
        if free() <= 0:
            return False
        plan.append(PlannedRoom(t, parent, spine))
        return True

    def bedroom_without(sub_type: str) -> int | None:
        taken = {p.parent for p in plan if p.type == sub_type and p.parent is not None}
        for i, p in enumerate(plan):
            if p.type == "bedroom" and i not in taken:
                return i
        return None

    add("living room", spine=n_rooms < 5)
    add("kitchen")
    add("bathroom")
    add("bedroom")
    if n_rooms >= 5:
        add("hallway", spine=True)
    if n_rooms >= 6 and (n_rooms >= 8 or rng.random() < 0.85):
        add("entryway")
    if n_rooms >= 6 and (n_rooms >= 9 or rng.random() < 0.85):
        add("dining room")
    if n_rooms >= TWO_WING_ROOMS:
        add("hallway", spine=True)
    n_bed = bedroom_count(n_rooms, rng)
    n_bath = n_bed // 2 + 1
    # A share of what is left stays for optional rooms (closets, laundry, office, ...).
    reserved = int(round(free() * rng.uniform(0.2, 0.45)))
    while count("bedroom") < n_bed and free() > reserved and add("bedroom"):
        pass
    while count("bathroom") < n_bath and free() > reserved:
        # The second bathroom is the master bedroom's ensuite most of the time.
        parent = bedroom_without("bathroom") if rng.random() < 0.7 else None
        add("bathroom", parent)
    # Optional rooms by weight until the program is full.
    types = [o[0] for o in OPTIONAL_ROOMS]
    weights = np.array([o[1] for o in OPTIONAL_ROOMS])
    while free() > 0:
        ok = np.zeros(len(types), dtype=bool)
        for k, (t, _w, most, fewest) in enumerate(OPTIONAL_ROOMS):
            if n_rooms < fewest or count(t) >= most:
                continue
            if t == "closet" and bedroom_without("closet") is None:
                continue
            if t == "porch" and count("entryway") == 0:
                continue
            if t == "garage" and count("laundry room") == 0 and free() < 2:
                continue
            if t == "balcony" and count("living room") + count("bedroom") == 0:
                continue
            ok[k] = True
        if not ok.any():
            add("other room")
            continue
        p = np.where(ok, weights, 0.0)
        t = types[int(rng.choice(len(types), p=p / p.sum()))]
        if t == "closet":
            add("closet", bedroom_without("closet"))
        elif t == "bathroom":
            parent = bedroom_without("bathroom") if rng.random() < 0.6 else None
            add("bathroom", parent)
        elif t == "garage":
            if count("laundry room") == 0:
                add("laundry room")
            add("garage")
        else:
            add(t)
    assert all(p.type in ROOM_TYPES for p in plan)
    return plan


def _check_tables() -> None:
    """Import-time consistency of the tables (a typo here would silently skew every house)."""
    for o in OBJECTS.values():
        assert o.category in MPCAT40, o
        assert o.mount in MOUNTS, o
        assert o.color in COLOR_FAMILIES, o
    for t, entries in ROOM_OBJECTS.items():
        assert t in ROOM_TYPES, t
        for name, p, (lo, hi) in entries:
            assert name in OBJECTS, name
            assert 0 < p <= 1 and 1 <= lo <= hi, (t, name)
    for t in (*ROOM_WIDTHS, *SUB_ROOMS, *OUTDOOR_PARENTS, *SPINE_DOOR, *PRIVATE_WING):
        assert t in ROOM_TYPES, t
    for pair in (*ADJACENT_PAIRS, *DOOR_PRIORS):
        assert all(t in ROOM_TYPES for t in pair), pair
    for t, *_ in OPTIONAL_ROOMS:
        assert t in ROOM_TYPES and (t in ROOM_WIDTHS or t in SUB_ROOMS.get("bedroom", ())), t


_check_tables()
