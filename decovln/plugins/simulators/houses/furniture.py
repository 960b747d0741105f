"""Furniture catalogue: categories built from boxes, cylinders and spheres, with named colours.

A category's parts are given in its local frame: ``x`` across its width, ``y`` along its depth
with the back at ``y = -depth / 2`` (the side that goes against a wall), ``z`` up from the floor.
"""

from __future__ import annotations

from dataclasses import dataclass

COLORS: dict[str, tuple[float, float, float]] = {
    "red": (0.80, 0.12, 0.12),
    "blue": (0.15, 0.30, 0.85),
    "green": (0.15, 0.60, 0.20),
    "yellow": (0.95, 0.85, 0.15),
    "orange": (0.95, 0.50, 0.10),
    "purple": (0.55, 0.20, 0.70),
    "pink": (0.95, 0.50, 0.70),
    "brown": (0.50, 0.30, 0.12),
    "black": (0.08, 0.08, 0.08),
    "white": (0.95, 0.95, 0.95),
    "grey": (0.50, 0.50, 0.52),
    "teal": (0.10, 0.60, 0.60),
}
"""Named colours (RGB in [0, 1]); an object's ``color`` is one of these names."""

# Fixed accent colours of parts that do not take the object's colour.
ACCENTS: dict[str, tuple[float, float, float]] = {
    "wood": (0.55, 0.36, 0.18),
    "linen": (0.92, 0.90, 0.85),
    "screen": (0.05, 0.05, 0.08),
    "metal": (0.70, 0.70, 0.72),
    "leaf": (0.12, 0.55, 0.15),
    "water": (0.55, 0.75, 0.90),
    "glow": (1.00, 0.95, 0.70),
}


@dataclass(frozen=True)
class Part:
    """``shape`` is ``box`` (``dims`` = half extents), ``cylinder`` (radius, half height) or
    ``sphere`` (radius,); ``center`` is local (x, y, z); ``color`` is ``"main"`` or an accent name."""

    shape: str
    dims: tuple[float, ...]
    center: tuple[float, float, float]
    color: str = "main"


@dataclass(frozen=True)
class Category:
    name: str
    size: tuple[float, float, float]  # width (x), depth (y), height (z)
    parts: tuple[Part, ...]
    colors: tuple[str, ...]
    against_wall: bool = True


def _box(sx: float, sy: float, sz: float, cx: float = 0.0, cy: float = 0.0, z0: float = 0.0,
         color: str = "main") -> Part:
    """A box of full size ``(sx, sy, sz)`` standing at height ``z0`` centred at ``(cx, cy)``."""
    return Part("box", (sx / 2, sy / 2, sz / 2), (cx, cy, z0 + sz / 2), color)


def _cyl(r: float, h: float, cx: float = 0.0, cy: float = 0.0, z0: float = 0.0, color: str = "main") -> Part:
    return Part("cylinder", (r, h / 2), (cx, cy, z0 + h / 2), color)


CATEGORIES: dict[str, Category] = {c.name: c for c in (
    Category("bed", (1.6, 2.0, 0.9), (
        _box(1.6, 2.0, 0.45), _box(1.5, 1.5, 0.12, cy=0.2, z0=0.45, color="linen"),
        _box(1.6, 0.12, 0.9, cy=-0.94, color="wood"),
    ), ("blue", "red", "green", "purple", "pink")),
    Category("nightstand", (0.5, 0.45, 0.55), (_box(0.5, 0.45, 0.55),), ("brown", "white", "black")),
    Category("wardrobe", (1.2, 0.6, 2.0), (_box(1.2, 0.6, 2.0), _box(0.04, 0.02, 1.6, cy=0.31, z0=0.2, color="metal")),
             ("brown", "white", "grey")),
    Category("dresser", (1.0, 0.5, 0.9), (_box(1.0, 0.5, 0.9), _box(0.9, 0.02, 0.05, cy=0.26, z0=0.6, color="metal")),
             ("white", "brown", "teal")),
    Category("sofa", (2.0, 0.9, 0.85), (
        _box(2.0, 0.7, 0.45, cy=0.1), _box(2.0, 0.2, 0.85, cy=-0.35),
        _box(0.2, 0.7, 0.65, cx=-0.9, cy=0.1), _box(0.2, 0.7, 0.65, cx=0.9, cy=0.1),
    ), ("red", "blue", "green", "grey", "orange")),
    Category("armchair", (0.9, 0.9, 0.85), (_box(0.9, 0.7, 0.45, cy=0.1), _box(0.9, 0.2, 0.85, cy=-0.35)),
             ("yellow", "green", "blue", "orange")),
    Category("coffee table", (1.0, 0.6, 0.45), (_box(1.0, 0.6, 0.06, z0=0.39, color="wood"), _box(0.7, 0.3, 0.39)),
             ("black", "white", "brown"), against_wall=False),
    Category("tv", (1.2, 0.45, 1.15), (_box(1.2, 0.45, 0.5), _box(1.1, 0.06, 0.65, cy=-0.1, z0=0.5, color="screen")),
             ("black", "white", "brown")),
    Category("bookshelf", (1.0, 0.35, 1.9), (
        _box(1.0, 0.35, 1.9), _box(0.9, 0.02, 0.5, cy=0.17, z0=0.3, color="linen"),
        _box(0.9, 0.02, 0.5, cy=0.17, z0=1.1, color="linen"),
    ), ("brown", "white", "black")),
    Category("plant", (0.5, 0.5, 1.2), (_cyl(0.2, 0.4), Part("sphere", (0.3,), (0.0, 0.0, 0.85), "leaf")),
             ("orange", "white", "blue", "grey")),
    Category("lamp", (0.4, 0.4, 1.6), (_cyl(0.18, 0.04), _cyl(0.03, 1.3, z0=0.04, color="metal"),
                                       _cyl(0.2, 0.3, z0=1.3)), ("yellow", "white", "red")),
    Category("fridge", (0.8, 0.7, 1.9), (_box(0.8, 0.7, 1.9), _box(0.04, 0.02, 0.6, cx=0.3, cy=0.36, z0=1.0, color="metal")),
             ("white", "grey", "red")),
    Category("oven", (0.7, 0.65, 0.9), (_box(0.7, 0.65, 0.9), _box(0.5, 0.02, 0.35, cy=0.33, z0=0.3, color="screen")),
             ("black", "white", "grey")),
    Category("counter", (1.6, 0.65, 0.9), (_box(1.6, 0.65, 0.85), _box(1.6, 0.65, 0.05, z0=0.85, color="linen")),
             ("white", "brown", "grey", "teal")),
    Category("sink", (0.6, 0.5, 0.9), (_box(0.6, 0.5, 0.8), _box(0.4, 0.3, 0.1, cy=0.05, z0=0.8, color="water")),
             ("white", "grey")),
    Category("table", (1.6, 0.9, 0.75), (_box(1.6, 0.9, 0.06, z0=0.69), _box(0.3, 0.3, 0.69, color="wood")),
             ("brown", "white", "black"), against_wall=False),
    Category("chair", (0.45, 0.45, 0.9), (_box(0.45, 0.45, 0.45), _box(0.45, 0.08, 0.45, cy=-0.19, z0=0.45)),
             ("brown", "black", "red", "white")),
    Category("toilet", (0.45, 0.7, 0.8), (_box(0.4, 0.5, 0.4, cy=0.1), _box(0.45, 0.2, 0.8, cy=-0.25)), ("white",)),
    Category("bathtub", (0.8, 1.7, 0.55), (_box(0.8, 1.7, 0.55), _box(0.6, 1.5, 0.02, z0=0.55, color="water")),
             ("white", "blue")),
    Category("desk", (1.3, 0.7, 0.75), (_box(1.3, 0.7, 0.06, z0=0.69), _box(0.4, 0.6, 0.69, cx=0.4, color="wood")),
             ("brown", "white", "black")),
    Category("washing machine", (0.6, 0.6, 0.85), (
        _box(0.6, 0.6, 0.85), Part("cylinder", (0.18, 0.02), (0.0, 0.31, 0.45), "screen"),
    ), ("white", "grey")),
)}

# Room type -> list of (category, probability of at least one, maximum count).
ROOM_CONTENTS: dict[str, tuple[tuple[str, float, int], ...]] = {
    "bedroom": (("bed", 1.0, 1), ("nightstand", 0.8, 2), ("wardrobe", 0.8, 1), ("dresser", 0.4, 1),
                ("lamp", 0.5, 1), ("plant", 0.3, 1), ("desk", 0.25, 1)),
    "kitchen": (("fridge", 1.0, 1), ("oven", 1.0, 1), ("counter", 0.9, 2), ("sink", 0.8, 1),
                ("table", 0.4, 1), ("plant", 0.3, 1)),
    "living room": (("sofa", 1.0, 1), ("tv", 0.9, 1), ("coffee table", 0.8, 1), ("armchair", 0.6, 2),
                    ("bookshelf", 0.5, 1), ("plant", 0.7, 2), ("lamp", 0.6, 1)),
    "bathroom": (("toilet", 1.0, 1), ("sink", 1.0, 1), ("bathtub", 0.7, 1), ("washing machine", 0.3, 1),
                 ("plant", 0.2, 1)),
    "office": (("desk", 1.0, 1), ("chair", 1.0, 1), ("bookshelf", 0.9, 2), ("lamp", 0.5, 1),
               ("plant", 0.5, 1), ("armchair", 0.3, 1)),
    "dining room": (("table", 1.0, 1), ("chair", 1.0, 4), ("plant", 0.6, 1), ("bookshelf", 0.3, 1),
                    ("lamp", 0.4, 1)),
    "hallway": (("plant", 0.6, 1), ("lamp", 0.4, 1), ("bookshelf", 0.3, 1)),
}

# Room type -> (wall colour, floor colour), RGB.
ROOM_STYLES: dict[str, tuple[tuple[float, float, float], tuple[float, float, float]]] = {
    "bedroom": ((0.72, 0.80, 0.93), (0.62, 0.46, 0.32)),
    "kitchen": ((0.96, 0.93, 0.70), (0.75, 0.75, 0.75)),
    "living room": ((0.93, 0.86, 0.78), (0.48, 0.32, 0.20)),
    "bathroom": ((0.70, 0.92, 0.90), (0.90, 0.90, 0.95)),
    "office": ((0.80, 0.88, 0.72), (0.40, 0.40, 0.45)),
    "dining room": ((0.95, 0.78, 0.72), (0.55, 0.38, 0.25)),
    "hallway": ((0.85, 0.85, 0.85), (0.35, 0.25, 0.18)),
}
