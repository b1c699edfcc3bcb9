"""Small procedural semantic floorplans for the segmentation stage's training renders.

Buildings are a rectangle (sometimes with a corner cut off) split by recursive binary
space partition into rooms. Every split wall gets one or two doors (free cells labelled
door, as the dataset spec wants); exterior walls get windows (occupied cells labelled
window), with the odd window on an interior wall; a few square pillars (wall) add
clutter. :func:`generate_corridor_building` makes office wings instead: long corridors
lined with rooms, the views a robot driving through an office has. Ids follow the
spec's example: ``{1: wall, 2: door, 3: window}``.

This generator only has to give the renderer variety; it is independent of
``sedar_jax.sim.office`` (the localiser's simulator) on purpose: more kinds of building.
"""

from __future__ import annotations

import numpy as np

from sedar_jax.io.maps import FREE, OCCUPIED, UNKNOWN, SemanticMap

WALL, DOOR, WINDOW = 1, 2, 3
MAP_CLASSES = {WALL: "wall", DOOR: "door", WINDOW: "window"}
#: width range of the wide doors of ``generate_building(wide_doors=...)``, metres
WIDE_DOOR_M = (1.4, 4.0)
#: second seed word of the stream that draws the wide doors
WIDE_DOOR_STREAM = 0x5EDA


def _split(rng: np.random.Generator, box: tuple[int, int, int, int], min_room: int, out: list) -> None:
    """Recursive BSP: append (r0, c0, r1, c1, axis, pos) split records and leaf rooms."""
    r0, c0, r1, c1 = box
    h, w = r1 - r0, c1 - c0
    can_r, can_c = h >= 2 * min_room, w >= 2 * min_room
    if not (can_r or can_c) or (rng.random() < 0.15 and h * w < 36 * min_room * min_room):
        out.append(("room", box))
        return
    axis = 0 if (can_r and (not can_c or h > w or (h == w and rng.random() < 0.5))) else 1
    if axis == 0:
        pos = int(rng.integers(r0 + min_room, r1 - min_room + 1))
        out.append(("split", (r0, c0, r1, c1), 0, pos))
        _split(rng, (r0, c0, pos, c1), min_room, out)
        _split(rng, (pos, c0, r1, c1), min_room, out)
    else:
        pos = int(rng.integers(c0 + min_room, c1 - min_room + 1))
        out.append(("split", (r0, c0, r1, c1), 1, pos))
        _split(rng, (r0, c0, r1, pos), min_room, out)
        _split(rng, (r0, pos, r1, c1), min_room, out)


def _semantic_map(
    labels: np.ndarray, outside: np.ndarray, res: float, source: str, **meta: object
) -> SemanticMap:
    """The map of a generated label grid (u8[H, W]): walls and windows occupied, doors
    and the rest free, unlabelled cells ``outside`` (bool[H, W]) the building unknown;
    ``meta["inside"]`` marks the free cells inside, next to any other ``meta``."""
    occupancy = np.where((labels == WALL) | (labels == WINDOW), OCCUPIED, FREE).astype(np.int8)
    occupancy[outside & (labels == 0)] = UNKNOWN
    inside = (occupancy == FREE) & (labels == 0) & ~outside
    return SemanticMap(
        occupancy=occupancy,
        labels=labels,
        classes=dict(MAP_CLASSES),
        resolution=res,
        origin=(0.0, 0.0, 0.0),
        source=source,
        meta={"inside": inside, **meta},
    )


def _cut_openings(
    rng: np.random.Generator,
    labels: np.ndarray,
    length: int,
    place: callable,
    width_cells: tuple[int, int],
    count: int,
    margin: int,
) -> None:
    """Cut up to ``count`` non-overlapping openings of random width along a wall of ``length`` cells."""
    used: list[tuple[int, int]] = []
    for _ in range(count * 4):
        if len(used) >= count:
            break
        w = int(rng.integers(width_cells[0], width_cells[1] + 1))
        if length - 2 * margin - w <= 0:
            return
        a = int(rng.integers(margin, length - margin - w + 1))
        if any(a < b1 + margin and b0 < a + w + margin for b0, b1 in used):
            continue
        used.append((a, a + w))
        place(a, a + w)


def _fitting_width(wanted: tuple[int, int], room: int, fallback: tuple[int, int]) -> tuple[int, int]:
    """``wanted`` (min, max cells) capped at ``room`` cells; ``fallback`` where its min does not fit."""
    if room < wanted[0]:
        return fallback
    return wanted[0], min(wanted[1], room)


def generate_building(
    seed: int,
    resolution: float | None = None,
    size_m: tuple[float, float] | None = None,
    wide_doors: float = 0.0,
) -> SemanticMap:
    """A random multi-room building as a :class:`SemanticMap`.

    Args:
        seed: generator seed; the same seed gives the same building.
        resolution: metres per cell (default: 0.05 or 0.1 at random).
        size_m: (width, height) of the building's bounding box in metres (default random 7-22 m).
        wide_doors: chance per interior wall that its doors are wide openings (double,
            sliding or folding doors, WIDE_DOOR_M wide), and half that chance per
            exterior side of a wide patio or balcony door. Real plans have many: in each
            of the shared R2V and ZInD plans 20-60 % of the doors are over 1.3 m wide.
            Drawn from a stream of their own, so 0 gives the same building as before it
            existed.

    Returns:
        The map; ``meta["inside"]`` is a bool[H, W] mask of the free cells inside the building.
    """
    rng = np.random.default_rng(seed)
    wide = np.random.default_rng([seed, WIDE_DOOR_STREAM])
    res = float(resolution if resolution is not None else rng.choice([0.05, 0.05, 0.1]))
    if size_m is None:
        size_m = (float(rng.uniform(7.0, 22.0)), float(rng.uniform(7.0, 22.0)))
    margin = round(1.0 / res)
    bw, bh = round(size_m[0] / res), round(size_m[1] / res)
    H, W = bh + 2 * margin, bw + 2 * margin
    thick = max(2, round(rng.uniform(0.1, 0.3) / res))
    ext_thick = max(thick, round(rng.uniform(0.15, 0.35) / res))
    labels = np.zeros((H, W), np.uint8)
    r0, c0, r1, c1 = margin, margin, margin + bh, margin + bw

    # exterior walls (a band just inside the bounding box)
    labels[r0:r1, c0:c1] = WALL
    labels[r0 + ext_thick : r1 - ext_thick, c0 + ext_thick : c1 - ext_thick] = 0
    inner = (r0 + ext_thick, c0 + ext_thick, r1 - ext_thick, c1 - ext_thick)

    min_room = round(rng.uniform(2.2, 4.0) / res)
    records: list = []
    _split(rng, inner, min_room, records)
    door_w = (round(0.75 / res), round(1.4 / res))
    wide_w = (round(WIDE_DOOR_M[0] / res), round(WIDE_DOOR_M[1] / res))
    win_w = (round(0.6 / res), round(2.4 / res))
    edge = max(1, round(0.25 / res))
    for rec in records:
        if rec[0] != "split":
            continue
        (sr0, sc0, sr1, sc1), axis, pos = rec[1], rec[2], rec[3]
        half = thick // 2
        if axis == 0:
            rows = slice(pos - half, pos - half + thick)
            labels[rows, sc0:sc1] = WALL

            def place_door(a: int, b: int, rows: slice = rows, sc0: int = sc0) -> None:
                labels[rows, sc0 + a : sc0 + b] = DOOR

            def place_win(a: int, b: int, rows: slice = rows, sc0: int = sc0) -> None:
                labels[rows, sc0 + a : sc0 + b] = WINDOW

            length = sc1 - sc0
        else:
            cols = slice(pos - half, pos - half + thick)
            labels[sr0:sr1, cols] = WALL

            def place_door(a: int, b: int, cols: slice = cols, sr0: int = sr0) -> None:
                labels[sr0 + a : sr0 + b, cols] = DOOR

            def place_win(a: int, b: int, cols: slice = cols, sr0: int = sr0) -> None:
                labels[sr0 + a : sr0 + b, cols] = WINDOW

            length = sr1 - sr0
        n_doors = 1 + int(rng.random() < 0.3 and length * res > 8)
        this_door_w = door_w
        if wide.random() < wide_doors:
            this_door_w = _fitting_width(wide_w, length - 2 * edge - 1, door_w)
        _cut_openings(rng, labels, length, place_door, this_door_w, n_doors, edge)
        if rng.random() < 0.12:
            _cut_openings(rng, labels, length, place_win, win_w, 1, edge)

    # windows (and the odd front door) on the exterior walls
    sides = [
        (slice(r0, r0 + ext_thick), c0, c1, 1),
        (slice(r1 - ext_thick, r1), c0, c1, 1),
        (slice(c0, c0 + ext_thick), r0, r1, 0),
        (slice(c1 - ext_thick, c1), r0, r1, 0),
    ]
    front = int(rng.integers(4))
    for k, (band, a0, a1, along_cols) in enumerate(sides):
        length = a1 - a0

        def place(
            a: int, b: int, band: slice = band, a0: int = a0, along_cols: int = along_cols, cls: int = WINDOW
        ) -> None:
            if along_cols:
                labels[band, a0 + a : a0 + b] = cls
            else:
                labels[a0 + a : a0 + b, band] = cls

        count = int(rng.integers(0, 2 + int(length * res / 3.0)))
        edge_ext = ext_thick + edge
        _cut_openings(rng, labels, length, place, win_w, count, edge_ext)
        if k == front and rng.random() < 0.6:
            _cut_openings(rng, labels, length, lambda a, b, p=place: p(a, b, cls=DOOR), door_w, 1, edge_ext)
        if wide.random() < wide_doors / 2:  # a patio door, over whatever window it meets
            patio_w = _fitting_width(wide_w, length - 2 * edge_ext - 1, door_w)
            _cut_openings(wide, labels, length, lambda a, b, p=place: p(a, b, cls=DOOR), patio_w, 1, edge_ext)

    # pillars: wall-labelled squares inside rooms
    for _ in range(int(rng.integers(0, 4))):
        s = max(2, round(rng.uniform(0.2, 0.5) / res))
        rr = int(rng.integers(inner[0] + 2 * s, max(inner[0] + 2 * s + 1, inner[2] - 3 * s)))
        cc = int(rng.integers(inner[1] + 2 * s, max(inner[1] + 2 * s + 1, inner[3] - 3 * s)))
        if not np.any(labels[rr - 2 * s : rr + 3 * s, cc - 2 * s : cc + 3 * s] == DOOR):
            labels[rr : rr + s, cc : cc + s] = WALL

    # sometimes cut a corner off the building (an L-shape): walls around it, outside unknown
    outside = np.zeros((H, W), bool)
    outside[:r0, :] = outside[r1:, :] = outside[:, :c0] = outside[:, c1:] = True
    if rng.random() < 0.35 and bw * res > 10 and bh * res > 10:
        cr = int(rng.integers(bh // 4, bh // 2))
        cw = int(rng.integers(bw // 4, bw // 2))
        corner = int(rng.integers(4))
        rs = slice(r0, r0 + cr) if corner < 2 else slice(r1 - cr, r1)
        cs = slice(c0, c0 + cw) if corner % 2 == 0 else slice(c1 - cw, c1)
        labels[rs, cs] = WALL
        ir = slice(rs.start, rs.stop - ext_thick) if corner < 2 else slice(rs.start + ext_thick, rs.stop)
        ic = slice(cs.start, cs.stop - ext_thick) if corner % 2 == 0 else slice(cs.start + ext_thick, cs.stop)
        labels[ir, ic] = 0
        outside[ir, ic] = True

    return _semantic_map(labels, outside, res, f"generate_building(seed={seed})")


def _room_spans(rng: np.random.Generator, start: int, stop: int, width_cells: tuple[int, int]) -> list:
    """Split [start, stop) into consecutive (a, b) room spans of random width (cells)."""
    spans, a = [], start
    while stop - a >= 2 * width_cells[0]:
        b = a + int(rng.integers(width_cells[0], width_cells[1] + 1))
        if stop - b < width_cells[0]:
            break
        spans.append((a, b))
        a = b
    spans.append((a, stop))
    return spans


def generate_corridor_building(seed: int, resolution: float | None = None) -> SemanticMap:
    """A random office wing: one or two long corridors lined with rooms, as a :class:`SemanticMap`.

    :func:`generate_building`'s rooms are seldom more than a few metres across, so its
    renders rarely look down a corridor: far walls 10-40 m away and doors seen at a
    grazing angle, which is most of what a robot driving through an office sees. Here a
    corridor 1.6-2.8 m wide and 14-40 m long runs between two rows of rooms 2.8-5 m deep,
    each room with a door onto the corridor and most outer rooms with a window. A second
    corridor (half of the buildings) lies behind a back-to-back double row of rooms,
    joined to the first by one or two cross passages. Corridor ends get a window or an
    exterior door now and then.

    Args:
        seed: generator seed; the same seed gives the same building.
        resolution: metres per cell (default: 0.05 or 0.1 at random).

    Returns:
        The map. ``meta["inside"]``: bool[H, W] free cells inside the building;
        ``meta["corridors"]``: (r0, r1, c0, c1, axis) cell boxes of the corridors and
        passages, axis 0 = along the columns (world x), 1 = along the rows (world y).
    """
    rng = np.random.default_rng(seed)
    res = float(resolution if resolution is not None else rng.choice([0.05, 0.05, 0.1]))

    def cells(metres: float) -> int:
        return max(1, round(metres / res))

    margin = cells(1.0)
    thick = max(2, cells(rng.uniform(0.1, 0.25)))
    ext = max(thick, cells(rng.uniform(0.15, 0.35)))
    length = cells(rng.uniform(14.0, 40.0))
    corridor_w = cells(rng.uniform(1.6, 2.8))
    two = rng.random() < 0.5
    # bands from the top: outer rooms, corridor, rooms[, rooms back to back, corridor, outer rooms]
    kinds = (
        ["outer", "corridor", "inner", "inner", "corridor", "outer"]
        if two
        else ["outer", "corridor", "outer"]
    )
    sizes = [corridor_w if k == "corridor" else cells(rng.uniform(2.8, 5.0)) for k in kinds]
    H = 2 * margin + 2 * ext + sum(sizes) + thick * (len(sizes) - 1)
    W = 2 * margin + 2 * ext + length
    c0, c1 = margin + ext, margin + ext + length
    labels = np.zeros((H, W), np.uint8)
    labels[margin : H - margin, margin : W - margin] = WALL
    bands, r = [], margin + ext
    for kind, size in zip(kinds, sizes, strict=True):
        bands.append((kind, r, r + size))
        r += size + thick

    door_w = (cells(0.8), cells(1.2))
    room_w = (cells(2.4), cells(4.5))
    edge = cells(0.2)  # openings keep this far from a room's corners
    corridors = []
    inner_spans = _room_spans(rng, c0, c1, room_w) if two else []
    for i, (kind, a, b) in enumerate(bands):
        if kind == "corridor":
            labels[a:b, c0:c1] = 0
            corridors.append((a, b, c0, c1, 0))
            continue
        spans = inner_spans if kind == "inner" else _room_spans(rng, c0, c1, room_w)
        # the wall band towards this row's corridor, and the exterior one for outer rows
        towards = (a - thick, a) if i > 0 and bands[i - 1][0] == "corridor" else (b, b + thick)
        for s0, s1 in spans:
            labels[a:b, s0 + (thick if s0 > c0 else 0) : s1] = 0
            w = int(rng.integers(door_w[0], door_w[1] + 1))
            lo = s0 + edge + thick  # past the wall to the previous room
            if s1 - edge - w >= lo:
                d0 = int(rng.integers(lo, s1 - edge - w + 1))
                labels[towards[0] : towards[1], d0 : d0 + w] = DOOR
            if kind == "outer" and rng.random() < 0.7:
                exterior = (a - ext, a) if i == 0 else (b, b + ext)
                ww = int(rng.integers(cells(0.8), max(cells(0.8), min(cells(2.4), s1 - s0 - cells(0.6))) + 1))
                if s1 - edge - ww >= lo:
                    w0 = int(rng.integers(lo, s1 - edge - ww + 1))
                    labels[exterior[0] : exterior[1], w0 : w0 + ww] = WINDOW
            if s0 > c0 and rng.random() < 0.15:  # a door to the neighbouring room
                dh = int(rng.integers(door_w[0], door_w[1] + 1))
                if b - a - 2 * edge - dh > 0:
                    q = int(rng.integers(a + edge, b - edge - dh + 1))
                    labels[q : q + dh, s0 : s0 + thick] = DOOR
    if two:  # cross passages through the back-to-back rows join the two corridors
        top, bottom = bands[1][2], bands[4][1]
        picks = rng.choice(
            len(inner_spans), size=min(len(inner_spans), int(rng.integers(1, 3))), replace=False
        )
        for k in picks:
            s0, s1 = inner_spans[int(k)]
            p0 = s0 + thick
            p1 = min(s1, p0 + corridor_w)
            labels[top:bottom, p0:p1] = 0
            corridors.append((top, bottom, p0, p1, 1))
    # corridor ends: a window, an exterior door or plain wall
    for a, b, _p0, _p1, axis in corridors:
        if axis != 0:
            continue
        for end in (slice(c0 - ext, c0), slice(c1, c1 + ext)):
            u = rng.random()
            cls = WINDOW if u < 0.4 else DOOR if u < 0.65 else 0
            span = b - a
            w = min(span - 2, cells(rng.uniform(0.8, 1.6)))
            if cls and w > 0:
                q = a + int(rng.integers(0, span - w + 1))
                labels[q : q + w, end] = cls

    outside = np.ones((H, W), bool)
    outside[margin + ext : H - margin - ext, c0:c1] = False
    source = f"generate_corridor_building(seed={seed})"
    return _semantic_map(labels, outside, res, source, corridors=tuple(corridors))
