"""Procedural semantic floorplans: offices with long corridors of look-alike rooms.

The SeDAR paper (Mendez et al., ICRA 2018, Sec. V) localises in a ~49 x 49 m office
whose corridors are lined with similar rooms behind similarly spaced doors: the case
where a range-only filter stays multi-modal and the semantic labels (doors, windows)
have to break the symmetry. :func:`generate_office` builds maps of that kind:

* One or two long horizontal corridors (two for a building over 30 m deep), joined
  by one or two vertical connector corridors, every corridor end on an exterior wall.
* Bands of rooms on both sides of every corridor. A band has one module width
  (3-4 m) with the odd double or one-and-a-half room, and one door offset, so doors
  repeat at similar spacing. Rooms in deep bands (over 8 m) are sometimes split into
  a front room (door to the corridor) and a back room (door to the front room).
* Walls (class 1) about 0.2 m thick, occupied. Doors (class 2) are 0.9-1.0 m gaps
  through a wall: free in the occupancy image, door id in the labels. Windows
  (class 3) sit in exterior walls only, occupied.
* Outside the building: free, with a 1 m margin to the image border (like the shared
  CubiCasa/R2V conversions).

The building is carved out of a solid block: room and corridor interiors are cut
free, so whatever remains between them is wall. Everything is seeded
(``numpy.random.default_rng(seed)``) and deterministic.

:func:`generate_small_building` is a ~24 x 14 m single-corridor building of nearly
identical rooms (global localisation tests); :func:`generate_corridor` a ~10 x 4 m
straight corridor (tracking tests). :func:`default_office_path` is the shipped
office (seed :data:`DEFAULT_OFFICE_SEED`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from sedar_jax.io.maps import FREE, OCCUPIED, SemanticMap

WALL, DOOR, WINDOW = 1, 2, 3
CLASSES: dict[int, str] = {WALL: "wall", DOOR: "door", WINDOW: "window"}
DEFAULT_OFFICE_SEED = 2018

Box = tuple[int, int, int, int]
"""Pixel rectangle ``(row0, row1, col0, col1)``, half-open, image order (row 0 = top)."""


@dataclass(frozen=True, eq=False)
class OfficeLayout:
    """A generated floorplan and the rectangles it was built from (pixel boxes).

    Attributes:
        map: the semantic map.
        rooms: interiors of the rooms.
        corridors: interiors of the corridors (the long ones and the connectors).
        doors: door openings (each spans one wall's thickness).
        windows: window segments (each inside an exterior wall).
        building: the building's outer boundary (exterior walls included).
    """

    map: SemanticMap
    rooms: list[Box] = field(default_factory=list)
    corridors: list[Box] = field(default_factory=list)
    doors: list[Box] = field(default_factory=list)
    windows: list[Box] = field(default_factory=list)
    building: Box = (0, 0, 0, 0)


class _Px:
    """Metres -> whole pixels at one resolution."""

    def __init__(self, res: float) -> None:
        self.res = res

    def __call__(self, metres: float) -> int:
        return max(1, round(metres / self.res))


class _Canvas:
    """A solid block of wall that interiors, doors and windows are carved into."""

    def __init__(self, height: int, width: int, building: Box) -> None:
        self.solid = np.zeros((height, width), bool)
        self.labels = np.zeros((height, width), np.uint8)
        r0, r1, c0, c1 = building
        self.solid[r0:r1, c0:c1] = True
        self.labels[r0:r1, c0:c1] = WALL
        self.rooms: list[Box] = []
        self.corridors: list[Box] = []
        self.doors: list[Box] = []
        self.windows: list[Box] = []

    def carve(self, box: Box, kind: str) -> None:
        r0, r1, c0, c1 = box
        self.solid[r0:r1, c0:c1] = False
        self.labels[r0:r1, c0:c1] = 0
        (self.rooms if kind == "room" else self.corridors).append(box)

    def door(self, box: Box) -> None:
        r0, r1, c0, c1 = box
        self.solid[r0:r1, c0:c1] = False
        self.labels[r0:r1, c0:c1] = DOOR
        self.doors.append(box)

    def window(self, box: Box) -> None:
        r0, r1, c0, c1 = box
        self.labels[r0:r1, c0:c1] = WINDOW
        self.windows.append(box)


@dataclass(frozen=True)
class _Band:
    """A horizontal strip of rooms; ``corridor`` says on which side its corridor is."""

    row0: int
    row1: int
    corridor: str  # "above" or "below"
    exterior: bool  # its far side is an exterior wall


def _split_lengths(total: int, weights: np.ndarray) -> list[int]:
    """Integer lengths proportional to ``weights`` that add up to ``total``."""
    cuts = np.round(np.cumsum(weights) / np.sum(weights) * total).astype(int)
    return np.diff(np.concatenate([[0], cuts])).tolist()


def _room_spans(
    rng: np.random.Generator, col0: int, col1: int, module: int, wall: int, min_width: int
) -> list[tuple[int, int]]:
    """Split interior columns [col0, col1) into rooms separated by ``wall``-thick walls.

    Most rooms are ``module`` wide; some are 1.5x or 2x (the varied sizes); the
    leftover goes to the last room (or a last, narrower room when it is wide enough).
    """
    spans = []
    start = col0
    while col1 - start >= min_width:
        width = int(module * rng.choice([1.0, 1.5, 2.0], p=[0.75, 0.1, 0.15]))
        remaining = col1 - start
        if remaining - width - wall < min_width:
            width = remaining
        spans.append((start, start + width))
        start += width + wall
    if not spans:
        spans.append((col0, col1))
    elif spans[-1][1] != col1:
        # The leftover strip is too narrow for a room: widen the last one instead.
        spans[-1] = (spans[-1][0], col1)
    return spans


def _place_windows(
    canvas: _Canvas, rng: np.random.Generator, px: _Px, side: str, span: tuple[int, int], ext: tuple[int, int]
) -> None:
    """Windows along one room side that lies on an exterior wall.

    Args:
        side: "h" for a horizontal exterior wall (``span`` are columns, ``ext`` the
            wall's rows), "v" for a vertical one (``span`` rows, ``ext`` columns).
    """
    a, b = span
    margin = px(0.4)
    length = b - a - 2 * margin
    if length < px(0.8):
        return
    count = max(1, int((b - a) * px.res // 3.0))  # about one window per 3 m of facade
    slot = length / count
    for i in range(count):
        width = min(round(rng.uniform(1.0, 1.8) / px.res), int(slot) - px(0.3))
        if width < px(0.6):
            continue
        centre = a + margin + (i + 0.5) * slot
        w0 = round(centre - width / 2)
        if side == "h":
            canvas.window((ext[0], ext[1], w0, w0 + width))
        else:
            canvas.window((w0, w0 + width, ext[0], ext[1]))


def generate_office_layout(
    seed: int,
    width_m: float = 49.0,
    height_m: float = 49.0,
    resolution: float = 0.1,
    *,
    num_corridors: int | None = None,
    num_connectors: int | None = None,
    corridor_width_m: float = 2.2,
    wall_thickness_m: float = 0.2,
    margin_m: float = 1.0,
    room_width_m: tuple[float, float] = (3.0, 4.0),
    door_width_m: tuple[float, float] = (0.9, 1.0),
    split_probability: float = 0.5,
    big_rooms: bool = True,
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> OfficeLayout:
    """Generate an office floorplan and keep the rectangles it was built from.

    Args:
        seed: seed of the numpy Generator; the same arguments give the same map.
        width_m, height_m: map size in metres (the building is this less the margin).
        resolution: metres per pixel.
        num_corridors: 1 or 2 long horizontal corridors; None: 2 if height_m >= 30.
        num_connectors: vertical corridors joining two long corridors (1 or 2);
            None: drawn at random. Ignored with one corridor.
        corridor_width_m: clear width of every corridor.
        wall_thickness_m: thickness of every wall (exterior and interior).
        margin_m: free space between the building and the image border.
        room_width_m: range the module (standard room width) of each band is drawn
            from; a band keeps one module so its doors repeat at similar spacing.
        door_width_m: range of door widths.
        split_probability: chance that a room in a band deeper than 8 m is split
            into a front room and a back room.
        big_rooms: allow 1.5x and 2x module rooms (varied sizes).
        origin: map origin (x, y, yaw) as in map_server.

    Returns:
        The :class:`OfficeLayout`; ``layout.map`` has classes {1: wall, 2: door,
        3: window}.
    """
    rng = np.random.default_rng(seed)
    px = _Px(resolution)
    height, width = round(height_m / resolution), round(width_m / resolution)
    margin, wall, corridor = px(margin_m), px(wall_thickness_m), px(corridor_width_m)
    building = (margin, height - margin, margin, width - margin)
    canvas = _Canvas(height, width, building)
    row0, row1 = margin + wall, height - margin - wall  # interior rows
    col0, col1 = margin + wall, width - margin - wall
    if num_corridors is None:
        num_corridors = 2 if height_m >= 30.0 else 1
    if num_corridors not in (1, 2):
        raise ValueError(f"num_corridors must be 1 or 2, got {num_corridors}")

    # Strips from top to bottom, separated by walls.
    kinds = (
        ["band", "corridor", "band"]
        if num_corridors == 1
        else ["band", "corridor", "band", "band", "corridor", "band"]
    )
    band_total = (row1 - row0) - num_corridors * corridor - (len(kinds) - 1) * wall
    num_bands = kinds.count("band")
    if band_total < num_bands * px(2.5):
        raise ValueError(f"a {height_m} m tall map is too small for {num_corridors} corridor(s)")
    depths = iter(_split_lengths(band_total, 1.0 + rng.uniform(-0.12, 0.12, num_bands)))
    strips: list[tuple[str, int, int]] = []
    row = row0
    for kind in kinds:
        size = corridor if kind == "corridor" else next(depths)
        strips.append((kind, row, row + size))
        row += size + wall

    long_corridors = [(r0, r1) for kind, r0, r1 in strips if kind == "corridor"]
    for r0, r1 in long_corridors:
        canvas.carve((r0, r1, col0, col1), "corridor")
    bands = []
    for i, (kind, r0, r1) in enumerate(strips):
        if kind != "band":
            continue
        above = i > 0 and strips[i - 1][0] == "corridor"
        bands.append(_Band(r0, r1, "above" if above else "below", exterior=(i == 0 or i == len(strips) - 1)))

    # Connectors: vertical corridors through the two middle bands.
    connectors: list[tuple[int, int]] = []
    if num_corridors == 2:
        if num_connectors is None:
            num_connectors = int(rng.integers(1, 3))
        span = col1 - col0
        if num_connectors == 1:
            centres = [rng.uniform(0.3, 0.7)]
        else:
            centres = [rng.uniform(0.12, 0.3), rng.uniform(0.7, 0.88)]
        for c in centres:
            c0 = col0 + int(c * span) - corridor // 2
            connectors.append((c0, c0 + corridor))
            canvas.carve((long_corridors[0][1], long_corridors[1][0], c0, c0 + corridor), "corridor")

    min_room = px(2.4)
    for band in bands:
        segments = [(col0, col1)]
        if connectors and not band.exterior:
            segments, start = [], col0
            for c0, c1 in connectors:
                segments.append((start, c0 - wall))
                start = c1 + wall
            segments.append((start, col1))
        module = px(rng.uniform(*room_width_m))
        door_offset = px(rng.uniform(0.3, 0.7))
        door_at_left = bool(rng.random() < 0.5)
        for s0, s1 in segments:
            if s1 - s0 < min_room:
                continue
            if big_rooms:
                spans = _room_spans(rng, s0, s1, module, wall, min_room)
            else:
                spans = _even_spans(s0, s1, module, wall, min_room)
            for c0, c1 in spans:
                _build_room(
                    canvas,
                    rng,
                    px,
                    band,
                    (c0, c1),
                    module,
                    wall,
                    (door_offset, door_at_left),
                    door_width_m,
                    split_probability,
                    (row0, row1, col0, col1),
                    margin,
                )

    # Corridor ends on the exterior walls may have a window.
    for r0, r1 in long_corridors:
        for ext in ((margin, margin + wall), (col1, col1 + wall)):
            if rng.random() < 0.7:
                _place_windows(canvas, rng, px, "v", (r0, r1), ext)

    occupancy = np.where(canvas.solid, OCCUPIED, FREE).astype(np.int8)
    semantic_map = SemanticMap(
        occupancy=occupancy,
        labels=canvas.labels,
        classes=dict(CLASSES),
        resolution=float(resolution),
        origin=tuple(float(v) for v in origin),
    )
    return OfficeLayout(
        map=semantic_map,
        rooms=canvas.rooms,
        corridors=canvas.corridors,
        doors=canvas.doors,
        windows=canvas.windows,
        building=building,
    )


def _even_spans(col0: int, col1: int, module: int, wall: int, min_width: int) -> list[tuple[int, int]]:
    """Rooms of (almost) exactly one module each: the look-alike rows of a test map."""
    count = max(1, (col1 - col0 + wall) // (module + wall))
    widths = _split_lengths((col1 - col0) - (count - 1) * wall, np.ones(count))
    spans, start = [], col0
    for w in widths:
        spans.append((start, start + w))
        start += w + wall
    return [s for s in spans if s[1] - s[0] >= min_width] or [(col0, col1)]


def _build_room(
    canvas: _Canvas,
    rng: np.random.Generator,
    px: _Px,
    band: _Band,
    cols: tuple[int, int],
    module: int,
    wall: int,
    door_rule: tuple[int, bool],
    door_width_m: tuple[float, float],
    split_probability: float,
    interior: Box,
    margin: int,
) -> None:
    """Carve one room slot of a band (maybe split front/back), its doors and windows."""
    c0, c1 = cols
    row0, row1, col0, col1 = interior
    door_offset, door_at_left = door_rule
    depth = band.row1 - band.row0
    split = depth > px(8.0) and rng.random() < split_probability
    if split:
        front = int(depth * rng.uniform(0.45, 0.6))
        if band.corridor == "above":
            front_rows, back_rows = (band.row0, band.row0 + front), (band.row0 + front + wall, band.row1)
            split_wall = (band.row0 + front, band.row0 + front + wall)
        else:
            front_rows, back_rows = (band.row1 - front, band.row1), (band.row0, band.row1 - front - wall)
            split_wall = (band.row1 - front - wall, band.row1 - front)
        rooms = [front_rows, back_rows]
    else:
        rooms = [(band.row0, band.row1)]
        split_wall = None
    for r0, r1 in rooms:
        canvas.carve((r0, r1, c0, c1), "room")

    # Doors onto the corridor: at the band's offset from one partition; a wide room
    # gets one at each end, so the door rhythm stays regular.
    if band.corridor == "above":
        corridor_wall = (band.row0 - wall, band.row0)
    else:
        corridor_wall = (band.row1, band.row1 + wall)
    widths = [px(rng.uniform(*door_width_m)) for _ in range(2)]
    wide = (c1 - c0) >= 1.4 * module
    doors = []  # (first column, width)
    if door_at_left or wide:
        doors.append((c0 + door_offset, widths[0]))
    if not door_at_left or wide:
        doors.append((c1 - door_offset - widths[1], widths[1]))
    for start, w in doors:
        pos = int(np.clip(start, c0 + 1, c1 - w - 1))
        canvas.door((corridor_wall[0], corridor_wall[1], pos, pos + w))
    if split_wall is not None:
        w = widths[0]
        pos = int(rng.integers(c0 + px(0.3), max(c0 + px(0.3) + 1, c1 - w - px(0.3))))
        canvas.door((split_wall[0], split_wall[1], pos, pos + w))

    # Windows on whichever sides of these rooms are exterior walls.
    for r0, r1 in rooms:
        if r0 == row0:
            _place_windows(canvas, rng, px, "h", (c0, c1), (margin, margin + wall))
        if r1 == row1:
            _place_windows(canvas, rng, px, "h", (c0, c1), (row1, row1 + wall))
        if c0 == col0:
            _place_windows(canvas, rng, px, "v", (r0, r1), (margin, margin + wall))
        if c1 == col1:
            _place_windows(canvas, rng, px, "v", (r0, r1), (col1, col1 + wall))


def generate_office(
    seed: int,
    width_m: float = 49.0,
    height_m: float = 49.0,
    resolution: float = 0.1,
    **options: object,
) -> SemanticMap:
    """A procedural office like the paper's (see the module docstring).

    Args:
        seed: seed of the numpy Generator (deterministic per seed).
        width_m, height_m: map size in metres (1 m margin included).
        resolution: metres per pixel.
        **options: the keyword options of :func:`generate_office_layout`.

    Returns:
        The semantic map, classes {1: wall, 2: door, 3: window}.
    """
    return generate_office_layout(seed, width_m, height_m, resolution, **options).map


def generate_small_building_layout(
    seed: int = 0, width_m: float = 24.0, height_m: float = 14.0, resolution: float = 0.05
) -> OfficeLayout:
    """Layout of :func:`generate_small_building`."""
    return generate_office_layout(
        seed,
        width_m,
        height_m,
        resolution,
        num_corridors=1,
        corridor_width_m=2.0,
        room_width_m=(3.6, 3.8),
        split_probability=0.0,
        big_rooms=False,
    )


def generate_small_building(
    seed: int = 0, width_m: float = 24.0, height_m: float = 14.0, resolution: float = 0.05
) -> SemanticMap:
    """A small office (default 24 x 14 m) of look-alike rooms along one corridor.

    Every room on a side has the same width and the same door offset, so a range-only
    filter cannot tell the rooms apart: the global localisation test case. Windows
    only on exterior walls, as in :func:`generate_office`.

    Args:
        seed: seed of the numpy Generator.
        width_m, height_m: map size, metres (at least 20 m wide; 1 m margin included).
        resolution: metres per pixel.
    """
    if width_m < 20.0:
        raise ValueError(f"the small building is at least 20 m wide, got {width_m}")
    return generate_small_building_layout(seed, width_m, height_m, resolution).map


def generate_corridor(
    length_m: float = 10.0,
    width_m: float = 4.0,
    corridor_width_m: float = 1.8,
    resolution: float = 0.05,
    *,
    wall_thickness_m: float = 0.2,
    end_margin_m: float = 0.5,
    doors_left: tuple[float, ...] = (2.0, 6.5),
    doors_right: tuple[float, ...] = (4.0,),
    windows_right: tuple[float, ...] = (7.5,),
    door_width_m: float = 0.9,
    end_windows: bool = True,
) -> SemanticMap:
    """A straight corridor along +x: the tracking-test map.

    The corridor's centreline is y = 0 and its clear interior starts at
    x = end_margin_m + wall_thickness_m; the map spans x in [0, length_m] and y in
    [-width_m / 2, width_m / 2] (origin = (0, -width_m / 2, 0)). Doors are openings in
    the side walls to the free space outside; the "left" wall is at +y.

    Args:
        length_m, width_m: map size, metres.
        corridor_width_m: clear width of the corridor.
        resolution: metres per pixel.
        wall_thickness_m: wall thickness.
        end_margin_m: free space between the end walls and the image border.
        doors_left, doors_right: x of each door's centre, metres.
        windows_right: x of the centre of each 1.2 m window in the right (-y) wall.
        door_width_m: door width.
        end_windows: a 1.0 m window in the middle of each end wall.
    """
    px = _Px(resolution)
    height, width = round(width_m / resolution), round(length_m / resolution)
    wall = px(wall_thickness_m)
    inner = px(corridor_width_m)
    top = (height - inner) // 2 - wall  # first row of the left (+y) wall
    left_end = px(end_margin_m)
    building = (top, top + inner + 2 * wall, left_end, width - left_end)
    canvas = _Canvas(height, width, building)
    rows = (top + wall, top + wall + inner)
    canvas.carve((rows[0], rows[1], left_end + wall, width - left_end - wall), "corridor")

    def col_at(x: float) -> int:
        return round(x / resolution)

    half = px(door_width_m) // 2
    for x in doors_left:
        canvas.door((top, top + wall, col_at(x) - half, col_at(x) - half + px(door_width_m)))
    for x in doors_right:
        canvas.door((rows[1], rows[1] + wall, col_at(x) - half, col_at(x) - half + px(door_width_m)))
    for x in windows_right:
        canvas.window((rows[1], rows[1] + wall, col_at(x) - px(0.6), col_at(x) + px(0.6)))
    if end_windows:
        mid, w = (rows[0] + rows[1]) // 2, px(0.5)
        canvas.window((mid - w, mid + w, left_end, left_end + wall))
        canvas.window((mid - w, mid + w, width - left_end - wall, width - left_end))
    occupancy = np.where(canvas.solid, OCCUPIED, FREE).astype(np.int8)
    return SemanticMap(
        occupancy=occupancy,
        labels=canvas.labels,
        classes=dict(CLASSES),
        resolution=float(resolution),
        origin=(0.0, -height * resolution / 2.0, 0.0),
    )


def default_office_path() -> Path:
    """``map.yaml`` of the shipped default office (``generate_office(DEFAULT_OFFICE_SEED)``)."""
    return Path(__file__).resolve().parent / "data" / "office" / "map.yaml"


def write_default_office(directory: Path | None = None) -> Path:
    """(Re)generate the shipped default office into ``directory`` (default: the package).

    Returns:
        The ``map.yaml`` path.
    """
    from sedar_jax.io.maps import save_map

    directory = default_office_path().parent if directory is None else Path(directory)
    return save_map(generate_office(DEFAULT_OFFICE_SEED), directory)


def count_summary(layout: OfficeLayout) -> dict[str, float]:
    """Counts and sizes of a layout (for reports and the demo)."""
    w, h = layout.map.size_m
    return {
        "width_m": w,
        "height_m": h,
        "resolution": layout.map.resolution,
        "rooms": len(layout.rooms),
        "corridors": len(layout.corridors),
        "doors": len(layout.doors),
        "windows": len(layout.windows),
        "free_fraction": float(np.mean(layout.map.occupancy == FREE)),
        "door_cells": int(np.sum(layout.map.labels == DOOR)),
        "window_cells": int(np.sum(layout.map.labels == WINDOW)),
        "room_area_m2_median": float(
            np.median([(b[1] - b[0]) * (b[3] - b[2]) for b in layout.rooms]) * layout.map.resolution**2
        )
        if layout.rooms
        else math.nan,
    }
