"""Hand-made tiny semantic maps for tests (built in memory, no files)."""

from __future__ import annotations

import numpy as np

from sedar_jax.io.maps import FREE, OCCUPIED, SemanticMap

WALL, DOOR, WINDOW = 1, 2, 3
CLASSES = {WALL: "wall", DOOR: "door", WINDOW: "window"}


def box_room(
    height: int = 40,
    width: int = 60,
    resolution: float = 0.1,
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> SemanticMap:
    """A rectangular room: 1-cell walls, a door in the top wall, a window in the right
    wall, and an inner wall stub, so rays meet every class."""
    occ = np.full((height, width), FREE, np.int8)
    lab = np.zeros((height, width), np.uint8)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = OCCUPIED
    lab[occ == OCCUPIED] = WALL
    # door gap in the top wall (row 0): free, labelled door
    occ[0, 20:28] = FREE
    lab[0, 20:28] = DOOR
    # window on the right wall (occupied, labelled window)
    lab[10:20, -1] = WINDOW
    # an inner wall stub
    occ[25:35, 30] = OCCUPIED
    lab[25:35, 30] = WALL
    return SemanticMap(occ, lab, dict(CLASSES), resolution, origin)


def corridor_with_rooms(num_rooms: int = 4, room: int = 30, resolution: float = 0.1) -> SemanticMap:
    """Identical rooms along a corridor (ambiguous, for global-localisation tests)."""
    height = room + 12
    width = num_rooms * room + 1
    occ = np.full((height, width), FREE, np.int8)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = OCCUPIED
    occ[room, :] = OCCUPIED
    for i in range(num_rooms + 1):
        occ[:room, min(i * room, width - 1)] = OCCUPIED
    lab = np.where(occ == OCCUPIED, WALL, 0).astype(np.uint8)
    for i in range(num_rooms):
        c = i * room + room // 2
        occ[room, c - 4 : c + 4] = FREE
        lab[room, c - 4 : c + 4] = DOOR
    return SemanticMap(occ, lab, dict(CLASSES), resolution, (0.0, 0.0, 0.0))


PILLAR = 4  # a class named in ``classes`` that no cell carries (see open_room)


def open_room(
    height: int = 24,
    width: int = 32,
    resolution: float = 0.1,
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> SemanticMap:
    """A room whose left wall has a plain free gap (no label), so rays can leave the map;
    a door in the top wall, a window on the right, a free-standing wall block, and a
    ``pillar`` class named in ``classes`` but carried by no cell."""
    occ = np.full((height, width), FREE, np.int8)
    lab = np.zeros((height, width), np.uint8)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = OCCUPIED
    lab[occ == OCCUPIED] = WALL
    gap = slice(height // 2 - 3, height // 2 + 3)
    occ[gap, 0] = FREE
    lab[gap, 0] = 0
    occ[0, 10:15] = FREE
    lab[0, 10:15] = DOOR
    lab[5:12, -1] = WINDOW
    occ[14:17, 20:23] = OCCUPIED
    lab[14:17, 20:23] = WALL
    classes = {**CLASSES, PILLAR: "pillar"}
    return SemanticMap(occ, lab, classes, resolution, origin)


def no_door_room(height: int = 16, width: int = 20, resolution: float = 0.05) -> SemanticMap:
    """A closed room with walls and a window but no door cell ("door" is still named in
    ``classes``), and a patch of unknown cells."""
    occ = np.full((height, width), FREE, np.int8)
    lab = np.zeros((height, width), np.uint8)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = OCCUPIED
    lab[occ == OCCUPIED] = WALL
    lab[4:9, 0] = WINDOW
    occ[6:8, 12:15] = -1
    return SemanticMap(occ, lab, dict(CLASSES), resolution, (-0.3, 0.4, -0.5))
