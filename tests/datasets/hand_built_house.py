"""A hand-built scene: a hallway along the south of a kitchen, a bathroom and a bedroom."""

import numpy as np

from decovln.core.interfaces import Doorway, Room, SceneObject, SceneSemantics


def house() -> SceneSemantics:
    rooms = [
        Room(0, "hallway", (0, 0, 10, 2)),
        Room(1, "kitchen", (0, 2, 3.5, 6)),
        Room(2, "bathroom", (3.5, 2, 5, 6)),
        Room(3, "bedroom", (5, 2, 9, 6)),
    ]
    doors = [Doorway((2, 2), (0, 1)), Doorway((4.2, 2), (0, 2)), Doorway((6.5, 2), (0, 3))]
    objects = [
        SceneObject(0, "fridge", "white", 1, (1, 5), (0.8, 0.8, 1.8)),
        SceneObject(1, "chair", "red", 1, (3, 4.5), (0.5, 0.5, 0.9)),
        SceneObject(2, "plant", "green", 0, (4, 0.4), (0.4, 0.4, 1.0)),
        SceneObject(3, "bed", "blue", 3, (7.5, 5), (2, 1.6, 0.6)),
        SceneObject(4, "chair", "red", 3, (8, 3), (0.5, 0.5, 0.9)),
    ]
    return SceneSemantics("test/house", rooms, doors, objects)


def kitchen_to_bedroom() -> np.ndarray:
    """Kitchen -> south through its door -> east along the hallway -> north into the bedroom -> east."""
    corners = [(2, 4), (2, 1), (6.5, 1), (6.5, 3.2), (7.5, 3.2)]
    points = []
    for a, b in zip(corners, corners[1:]):
        for t in np.linspace(0, 1, 20, endpoint=False):
            points.append(np.array(a) * (1 - t) + np.array(b) * t)
    points.append(corners[-1])
    return np.array(points, dtype=float)
