#!/usr/bin/env python
"""Independent first-person renderer for SeDAR sequences (dataset-format v1, camera frames).

Written from /work/shared/spec/dataset-format.md only.  Column ray casting through the
semantic floorplan grid: each image column marches its 2D ray through the map cells, the
cells become runs of constant "profile" (a list of occupied height intervals: floor,
ceiling, wall, closed door + lintel, open-door lintel, window = wall/glass/wall,
furniture box), and every pixel row takes the first interval its 3D ray meets (front
faces at run entry, top/bottom faces inside a run).  Shading is procedural (plaster,
wallpaper, wainscot, tiles; panel/flush/wood doors with frames and handles; windows with
frames, mullions, curtains or blinds and an outdoor or overexposed view; carpet, wood,
tile, linoleum floors; ceilings with lamps; furniture boxes), lit by room lamps with
Lambert falloff, orientation shading and ambient occlusion, then camera effects
(auto-exposure, white balance, vignette, optical and motion blur, noise, JPEG).

usage: python bench/independent_frames_b.py FLOORPLAN_DIR OUT_DIR --frames 200 --seed 0

Written by a second outside tester in session 18 from the spec alone, without sight of
the project's renderers or of bench/independent_frames.py, and importing no project
code: the unseen renderer of bench/cross_renderer.py.
"""

from __future__ import annotations

import argparse
import math
import shutil
from pathlib import Path

import cv2
import numpy as np
import yaml
from PIL import Image
from scipy import ndimage as ndi
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

cv2.setNumThreads(1)

# materials
M_NONE, M_FLOOR, M_CEIL, M_WALL, M_DOOR, M_GLASS, M_FURN, M_GROUND = range(8)
FLOOR_ID, CEIL_ID = 4, 5
W_IMG, H_IMG, HFOV = 160, 120, 58.0
NAN = np.nan


# ----------------------------------------------------------------------------- noise
def _hash(ix, iy, seed):
    h = (
        ix.astype(np.int64) * 374761393 + iy.astype(np.int64) * 668265263 + int(seed) * 982451653
    ) & 0xFFFFFFFF
    h = ((h ^ (h >> 13)) * 1274126177) & 0xFFFFFFFF
    h = h ^ (h >> 16)
    return (h & 0xFFFF).astype(np.float64) / 65535.0


def vnoise(x, y, seed):
    xf, yf = np.floor(x), np.floor(y)
    fx, fy = x - xf, y - yf
    fx = fx * fx * (3 - 2 * fx)
    fy = fy * fy * (3 - 2 * fy)
    xi, yi = xf.astype(np.int64), yf.astype(np.int64)
    a = _hash(xi, yi, seed)
    b = _hash(xi + 1, yi, seed)
    c = _hash(xi, yi + 1, seed)
    d = _hash(xi + 1, yi + 1, seed)
    return (a * (1 - fx) + b * fx) * (1 - fy) + (c * (1 - fx) + d * fx) * fy


def fbm(x, y, seed, octaves=3):
    out = np.zeros(np.shape(x))
    amp, tot = 1.0, 0.0
    for o in range(octaves):
        out += amp * vnoise(x * 2**o, y * 2**o, seed + 17 * o)
        tot += amp
        amp *= 0.5
    return out / tot


def cell_hash(ix, iy, seed):
    return _hash(np.asarray(ix), np.asarray(iy), seed)


# ----------------------------------------------------------------------------- map
class Scene:
    pass


def load_map(fp: Path):
    meta = yaml.safe_load((fp / "map.yaml").read_text())
    img = np.array(Image.open(fp / meta["image"]).convert("L")).astype(np.float64)
    p = img / 255.0 if int(meta.get("negate", 0)) else (255.0 - img) / 255.0
    occ = p > float(meta["occupied_thresh"])
    unknown = ~occ & ~(p < float(meta["free_thresh"]))
    lab = np.array(Image.open(fp / meta["labels"]))
    classes = {int(k): str(v) for k, v in meta["classes"].items()}
    ids = {v: k for k, v in classes.items()}
    origin = [float(v) for v in meta["origin"]]
    assert abs(origin[2]) < 1e-9, "rotated map origins not supported"
    # flip so that index [j, i] has j growing with y
    return dict(
        meta=meta,
        occ=np.flipud(occ | unknown),
        lab=np.flipud(lab),
        res=float(meta["resolution"]),
        ox=origin[0],
        oy=origin[1],
        ids=ids,
        classes=classes,
    )


def pick_colour(rng, kind):
    if kind == "paint":
        pal = [
            (0.93, 0.91, 0.86),
            (0.88, 0.86, 0.80),
            (0.82, 0.86, 0.84),
            (0.86, 0.82, 0.74),
            (0.74, 0.80, 0.86),
            (0.90, 0.80, 0.72),
            (0.80, 0.84, 0.70),
            (0.95, 0.95, 0.94),
            (0.70, 0.66, 0.62),
            (0.86, 0.74, 0.74),
            (0.60, 0.70, 0.76),
            (0.92, 0.88, 0.70),
        ]
    elif kind == "wood":
        pal = [
            (0.55, 0.36, 0.20),
            (0.42, 0.26, 0.14),
            (0.68, 0.50, 0.32),
            (0.30, 0.19, 0.11),
            (0.75, 0.60, 0.42),
            (0.60, 0.42, 0.26),
        ]
    elif kind == "fabric":
        pal = [
            (0.55, 0.20, 0.18),
            (0.20, 0.30, 0.45),
            (0.75, 0.70, 0.60),
            (0.35, 0.45, 0.30),
            (0.85, 0.83, 0.78),
            (0.50, 0.50, 0.52),
            (0.70, 0.55, 0.35),
            (0.25, 0.25, 0.28),
        ]
    elif kind == "carpet":
        pal = [
            (0.45, 0.42, 0.38),
            (0.30, 0.32, 0.40),
            (0.55, 0.50, 0.42),
            (0.40, 0.25, 0.22),
            (0.60, 0.60, 0.58),
            (0.35, 0.40, 0.32),
        ]
    elif kind == "tile":
        pal = [
            (0.85, 0.85, 0.83),
            (0.70, 0.68, 0.64),
            (0.55, 0.52, 0.48),
            (0.80, 0.76, 0.68),
            (0.40, 0.42, 0.45),
            (0.90, 0.88, 0.85),
        ]
    else:
        raise KeyError(kind)
    c = np.array(pal[rng.integers(len(pal))])
    return np.clip(c * rng.uniform(0.9, 1.08) + rng.normal(0, 0.02, 3), 0.02, 1.0)


def build_scene(fp: Path, rng: np.random.Generator) -> Scene:
    m = load_map(fp)
    S = Scene()
    S.__dict__.update(m)
    occ, lab, res = m["occ"], m["lab"], m["res"]
    wall_id, door_id, win_id = m["ids"].get("wall", 1), m["ids"].get("door", 2), m["ids"].get("window", 3)
    S.wall_id, S.door_id, S.win_id = wall_id, door_id, win_id
    door = (lab == door_id) & ~occ
    win = (lab == win_id) & occ
    Hm, Wm = occ.shape
    # building footprint: close gaps, fill holes
    r = 12
    yy, xx = np.mgrid[-r : r + 1, -r : r + 1]
    disk = xx**2 + yy**2 <= r * r
    struct = np.pad(occ | door, r + 3)
    foot = ndi.binary_fill_holes(ndi.binary_closing(struct, disk))[r + 3 : -r - 3, r + 3 : -r - 3]
    free = ~occ & ~door
    interior = foot & free
    rooms, nrooms = ndi.label(interior)
    dl, nd = ndi.label(door, np.ones((3, 3)))
    wl, nw = ndi.label(win, np.ones((3, 3)))
    S.rooms, S.nrooms, S.dl, S.nd, S.wl, S.nw = rooms, nrooms, dl, nd, wl, nw
    exterior = free & ~foot
    S.exterior = exterior

    # global parameters
    S.Hc = rng.uniform(2.4, 3.2)
    S.ch = rng.uniform(0.8, 1.3)
    base_door_h = rng.uniform(1.95, 2.15)
    S.door_h = np.clip(base_door_h + rng.normal(0, 0.03, nd + 1), 1.9, 2.2)
    base_sill, base_top = rng.uniform(0.6, 1.0), rng.uniform(1.9, 2.3)
    base_top = min(base_top, S.Hc - 0.15)
    S.sill = np.clip(base_sill + rng.normal(0, 0.03, nw + 1), 0.6, 1.0)
    S.wtop = np.clip(base_top + rng.normal(0, 0.03, nw + 1), 1.9, min(2.3, S.Hc - 0.1))

    # doors: bbox, orientation, adjacency
    S.door_info = []
    for k in range(1, nd + 1):
        cells = np.argwhere(dl == k)
        j0, i0 = cells.min(0)
        j1, i1 = cells.max(0)
        ring = ndi.binary_dilation(dl == k, np.ones((5, 5))) & ~(dl == k)
        adj = set(np.unique(rooms[ring & interior]).tolist()) - {0}
        ext = bool((ring & exterior).any())
        along_x = (i1 - i0) >= (j1 - j0)
        a0 = S.ox + i0 * res if along_x else S.oy + j0 * res
        width = ((i1 - i0 + 1) if along_x else (j1 - j0 + 1)) * res
        style = rng.choice(["panel", "flush", "wood", "panel", "flush_dark"])
        col = pick_colour(rng, "paint") if style in ("panel", "flush") else pick_colour(rng, "wood")
        if style == "flush_dark":
            col = col * 0.6
        if style == "panel" and rng.random() < 0.6:
            col = np.array([0.93, 0.93, 0.91]) * rng.uniform(0.9, 1.02)
        S.door_info.append(
            dict(
                cells=cells,
                adj=adj,
                ext=ext,
                along_x=along_x,
                a0=a0,
                width=width,
                style=style,
                col=col,
                frame=rng.random() < 0.75,
                frame_w=rng.uniform(0.05, 0.09),
                frame_col=(np.array([0.95, 0.95, 0.93]) if rng.random() < 0.6 else pick_colour(rng, "wood")),
                handle_side=rng.integers(2),
                knob=rng.random() < 0.3,
                metal=(np.array([0.75, 0.75, 0.76]) if rng.random() < 0.7 else np.array([0.80, 0.62, 0.28])),
                npanels=int(rng.choice([2, 3, 4])),
                centre=cells.mean(0)[::-1] * res + np.array([S.ox, S.oy]) + res / 2,
            )
        )
    # windows
    S.win_info = []
    p_over = rng.uniform(0.1, 0.7)
    for k in range(1, nw + 1):
        cells = np.argwhere(wl == k)
        j0, i0 = cells.min(0)
        j1, i1 = cells.max(0)
        along_x = (i1 - i0) >= (j1 - j0)
        a0 = S.ox + i0 * res if along_x else S.oy + j0 * res
        width = ((i1 - i0 + 1) if along_x else (j1 - j0 + 1)) * res
        u = rng.random()
        cover = "none" if u < 0.4 else ("curtain" if u < 0.75 else "blind")
        S.win_info.append(
            dict(
                cells=cells,
                along_x=along_x,
                a0=a0,
                width=width,
                frame_col=[
                    np.array([0.95, 0.95, 0.95]),
                    np.array([0.35, 0.25, 0.18]),
                    np.array([0.55, 0.56, 0.58]),
                ][rng.integers(3)],
                frame_w=rng.uniform(0.04, 0.07),
                mullion=width > 0.9 and rng.random() < 0.8,
                transom=rng.random() < 0.4,
                cover=cover,
                cl=rng.uniform(0.08, 0.35) * (rng.random() < 0.85),
                cr=rng.uniform(0.08, 0.35) * (rng.random() < 0.85),
                ccol=pick_colour(rng, "fabric"),
                bcover=rng.uniform(0.15, 0.8),
                bcol=pick_colour(rng, "paint"),
                slat=rng.uniform(0.025, 0.045),
                over=rng.random() < p_over,
                gain=rng.uniform(0.9, 2.2),
                centre=cells.mean(0)[::-1] * res + np.array([S.ox, S.oy]) + res / 2,
                seed=int(rng.integers(1 << 20)),
            )
        )
    S.outdoor = dict(
        seed=int(rng.integers(1 << 20)),
        trees=rng.random() < 0.6,
        grass=np.array([0.30, 0.42, 0.18]) * rng.uniform(0.8, 1.2),
        sun=rng.uniform(0.8, 1.4),
    )

    # room styles
    S.room_style = [None]
    edt_free = ndi.distance_transform_edt(~occ) * res
    building_wallstyle = rng.choice(
        ["paint", "stripes", "pattern", "wainscot", "tiles"], p=[0.4, 0.15, 0.15, 0.15, 0.15]
    )
    skirting = rng.random() < 0.8
    skirt_col = np.array([0.95, 0.95, 0.93]) if rng.random() < 0.6 else pick_colour(rng, "wood")
    skirt_h = rng.uniform(0.06, 0.12)
    for k in range(1, nrooms + 1):
        mask = rooms == k
        area = mask.sum() * res * res
        ws = (
            building_wallstyle
            if rng.random() < 0.5
            else rng.choice(["paint", "stripes", "pattern", "wainscot", "tiles"])
        )
        fs = rng.choice(["carpet", "wood", "tiles", "lino"], p=[0.25, 0.4, 0.2, 0.15])
        # lamps at well-cleared points
        lamps = []
        cand = np.argwhere(mask & (edt_free > 0.6 * max(edt_free[mask].max(), 0.1)))
        nl = 1 if area < 14 else 2
        for _ in range(nl):
            if len(cand) == 0:
                break
            c = cand[rng.integers(len(cand))]
            xy = c[::-1] * res + np.array([S.ox, S.oy]) + res / 2
            if all(np.hypot(*(xy - lamp[:2])) > 1.5 for lamp in lamps):
                lamps.append(np.array([xy[0], xy[1], S.Hc - 0.05]))
        on = rng.random() < 0.85
        S.room_style.append(
            dict(
                area=area,
                wall=ws,
                wc=pick_colour(rng, "paint"),
                wc2=pick_colour(rng, "paint") * rng.uniform(0.8, 1.0),
                wlow=pick_colour(rng, "wood") if rng.random() < 0.4 else pick_colour(rng, "paint"),
                wain_h=rng.uniform(0.8, 1.1),
                period=rng.uniform(0.08, 0.3),
                tile=rng.uniform(0.1, 0.25),
                floor=fs,
                fc=pick_colour(
                    rng, {"carpet": "carpet", "wood": "wood", "tiles": "tile", "lino": "tile"}[fs]
                ),
                fc2=pick_colour(rng, "tile"),
                plank_w=rng.uniform(0.1, 0.2),
                plank_l=rng.uniform(0.8, 2.0),
                plank_x=rng.random() < 0.5,
                ftile=rng.uniform(0.3, 0.6),
                checker=rng.random() < 0.3,
                cc=np.array([0.93, 0.93, 0.91]) * rng.uniform(0.9, 1.02),
                lamps=lamps,
                lamp_on=on,
                lamp_r=rng.uniform(0.12, 0.3),
                lamp_sq=rng.random() < 0.4,
                lamp_I=rng.uniform(0.5, 1.1),
                amb=rng.uniform(0.35, 0.6) * (1.0 if on else 1.3),
                seed=int(rng.integers(1 << 20)),
                skirting=skirting,
                skirt_col=skirt_col,
                skirt_h=skirt_h,
            )
        )
    S.room_style[0] = S.room_style[1] if nrooms else None

    # furniture boxes (label 0), kept away from doors
    furn = np.zeros_like(rooms)
    S.furn_info = [None]
    door_dist = ndi.distance_transform_edt(~door) * res
    for k in range(1, nrooms + 1):
        mask = rooms == k
        area = S.room_style[k]["area"]
        if area < 3.0:
            continue
        n = int(rng.integers(0, 3) + (area > 10) + (area > 25))
        tries = 0
        while n > 0 and tries < 80:
            tries += 1
            L = rng.uniform(0.5, 1.8)
            D = rng.uniform(0.35, 0.8)
            if rng.random() < 0.5:
                L, D = D, L
            ni, nj = max(int(L / res), 4), max(int(D / res), 4)
            cells = np.argwhere(mask & (edt_free > 0.03) & (edt_free < 0.2))
            if len(cells) == 0:
                break
            j, i = cells[rng.integers(len(cells))]
            j0, i0 = j - rng.integers(0, nj), i - rng.integers(0, ni)
            if j0 < 0 or i0 < 0 or j0 + nj > Hm or i0 + ni > Wm:
                continue
            sub = (slice(j0, j0 + nj), slice(i0, i0 + ni))
            if not mask[sub].all() or furn[sub].any():
                continue
            if door_dist[sub].min() < 1.1:
                continue
            # keep a 0.7 m gap to other furniture
            pj0, pi0 = max(j0 - 14, 0), max(i0 - 14, 0)
            if furn[pj0 : j0 + nj + 14, pi0 : i0 + ni + 14].any():
                continue
            hsel = rng.choice(["low", "table", "cab", "tall"], p=[0.3, 0.25, 0.3, 0.15])
            h = {
                "low": rng.uniform(0.35, 0.55),
                "table": rng.uniform(0.7, 0.8),
                "cab": rng.uniform(0.8, 1.1),
                "tall": rng.uniform(1.6, 2.1),
            }[hsel]
            col = pick_colour(
                rng, "wood" if rng.random() < 0.45 else ("fabric" if hsel == "low" else "paint")
            )
            S.furn_info.append(
                dict(
                    h=min(h, S.Hc - 0.3),
                    col=col,
                    drawers=hsel in ("cab", "tall") and rng.random() < 0.6,
                    room=k,
                    seed=int(rng.integers(1 << 20)),
                )
            )
            furn[sub] = len(S.furn_info) - 1
            n -= 1
    S.furn = furn

    # key grid: 0 outside, 1 wall, rooms, doors, windows, furniture
    key = np.zeros(occ.shape, np.int32)
    S.K_WALL = 1
    S.k_room0 = 2
    S.k_door0 = S.k_room0 + nrooms
    S.k_win0 = S.k_door0 + nd
    S.k_furn0 = S.k_win0 + nw
    nf = len(S.furn_info) - 1
    S.nkeys = S.k_furn0 + nf
    key[occ] = S.K_WALL
    key[rooms > 0] = S.k_room0 + rooms[rooms > 0] - 1
    key[dl > 0] = S.k_door0 + dl[dl > 0] - 1
    key[wl > 0] = S.k_win0 + wl[wl > 0] - 1
    key[furn > 0] = S.k_furn0 + furn[furn > 0] - 1
    S.key = key
    # key -> context room
    kr = np.full(S.nkeys, 0, np.int32)
    for k in range(1, nrooms + 1):
        kr[S.k_room0 + k - 1] = k
    for k, d in enumerate(S.door_info):
        kr[S.k_door0 + k] = min(d["adj"]) if d["adj"] else 0
    for k in range(1, nf + 1):
        kr[S.k_furn0 + k - 1] = S.furn_info[k]["room"]
    S.key_room = kr
    # static profiles [nkeys, 4] (lo, hi, mat); door entries set per frame
    lo = np.full((S.nkeys, 4), NAN)
    hi = np.full((S.nkeys, 4), NAN)
    mat = np.zeros((S.nkeys, 4), np.int32)
    inf = np.inf
    lo[0, 0], hi[0, 0], mat[0, 0] = -inf, 0.0, M_GROUND
    lo[1, 0], hi[1, 0], mat[1, 0] = -inf, inf, M_WALL
    for k in range(nrooms):
        kk = S.k_room0 + k
        lo[kk, :2] = [-inf, S.Hc]
        hi[kk, :2] = [0.0, inf]
        mat[kk, :2] = [M_FLOOR, M_CEIL]
    for k in range(nw):
        kk = S.k_win0 + k
        lo[kk, :3] = [-inf, S.sill[k + 1], S.wtop[k + 1]]
        hi[kk, :3] = [S.sill[k + 1], S.wtop[k + 1], inf]
        mat[kk, :3] = [M_WALL, M_GLASS, M_WALL]
    for k in range(1, nf + 1):
        kk = S.k_furn0 + k - 1
        lo[kk, :2] = [-inf, S.Hc]
        hi[kk, :2] = [S.furn_info[k]["h"], inf]
        mat[kk, :2] = [M_FURN, M_CEIL]
    S.lo, S.hi, S.mat = lo, hi, mat
    S.edt_obst = ndi.distance_transform_edt(~(occ | (furn > 0))) * res
    # smooth surface normals of the occupied cells (diagonal walls shade as planes)
    blur = ndi.gaussian_filter(occ.astype(np.float64), 1.0)
    gj, gi = np.gradient(blur)
    S.nrm_x, S.nrm_y = -gi, -gj
    S.edt_occ = edt_free
    return S


def set_doors(S, open_mask):
    """open_mask[k] for door k: open doorway (floor + lintel) or closed panel + lintel."""
    inf = np.inf
    lo, hi, mat = S.lo.copy(), S.hi.copy(), S.mat.copy()
    blocking = np.zeros(S.nkeys, bool)
    blocking[1] = True
    blocking[S.k_win0 : S.k_furn0] = True
    for k in range(S.nd):
        kk = S.k_door0 + k
        dh = S.door_h[k + 1]
        if open_mask[k]:
            lo[kk, :2] = [-inf, dh]
            hi[kk, :2] = [0.0, inf]
            mat[kk, :2] = [M_FLOOR, M_WALL]
        else:
            lo[kk, :2] = [-inf, dh]
            hi[kk, :2] = [dh, inf]
            mat[kk, :2] = [M_DOOR, M_WALL]
            blocking[kk] = True
    return lo, hi, mat, blocking


# ----------------------------------------------------------------------------- tracing
def trace(S, prof, x, y, yaw, ch, W, H, fx, fy, cx, cy, rmax=14.0, dr=0.01):
    lo, hi, mat, blocking = prof
    res = S.res
    u = np.arange(W, dtype=np.float64)
    b = np.arctan2(cx - u, fx)
    ang = yaw + b
    dx, dy = np.cos(ang), np.sin(ang)
    v = np.arange(H, dtype=np.float64)
    s = ((cy - v) / fy)[:, None] * np.cos(b)[None, :]  # dh / d(planar r)
    K = int(rmax / dr)
    rs = np.arange(0, K + 1) * dr  # rs[0] = camera
    gx = (x - S.ox) / res + rs[None, :] * dx[:, None] / res
    gy = (y - S.oy) / res + rs[None, :] * dy[:, None] / res
    ii, jj = np.floor(gx).astype(np.int64), np.floor(gy).astype(np.int64)
    Hm, Wm = S.key.shape
    inside = (ii >= 0) & (jj >= 0) & (ii < Wm) & (jj < Hm)
    keys = np.where(inside, S.key[np.clip(jj, 0, Hm - 1), np.clip(ii, 0, Wm - 1)], 0)

    def key_at(j, i):
        ok = (i >= 0) & (j >= 0) & (i < Wm) & (j < Hm)
        return np.where(ok, S.key[np.clip(j, 0, Hm - 1), np.clip(i, 0, Wm - 1)], 0)

    # supercover: a step that changes both cell indices passes through an intermediate
    # cell; if that one blocks, the ray stops there (no leaks through wall corners)
    diag = (ii[:, 1:] != ii[:, :-1]) & (jj[:, 1:] != jj[:, :-1])
    if diag.any():
        c_, k_ = np.nonzero(diag)
        ip, jp, inn, jn = ii[c_, k_], jj[c_, k_], ii[c_, k_ + 1], jj[c_, k_ + 1]
        with np.errstate(divide="ignore", invalid="ignore"):
            rx = (np.maximum(ip, inn) * res + S.ox - x) / dx[c_]
            ry = (np.maximum(jp, jn) * res + S.oy - y) / dy[c_]
        mi = np.where(rx < ry, inn, ip)
        mj = np.where(rx < ry, jp, jn)
        mk = key_at(mj, mi)
        sub = (blocking[mk] | (mk == keys[c_, k_ + 1])) & (mk != keys[c_, k_])
        c_, k_ = c_[sub], k_[sub]
        ii[c_, k_ + 1], jj[c_, k_ + 1], keys[c_, k_ + 1] = mi[sub], mj[sub], mk[sub]
    chg = keys[:, 1:] != keys[:, :-1]  # between sample k and k+1
    blk = chg & blocking[keys[:, 1:]]
    has_blk = blk.any(1)
    kb = np.where(has_blk, np.argmax(blk, 1), K)
    kidx = np.arange(K)[None, :]
    chg &= kidx <= kb[:, None]
    cc, kk = np.nonzero(chg)
    # exact crossing of the grid line between sample kk and kk+1
    ip, jp, inn, jn = ii[cc, kk], jj[cc, kk], ii[cc, kk + 1], jj[cc, kk + 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        lx = np.maximum(ip, inn) * res + S.ox
        rx = (lx - x) / dx[cc]
        ly = np.maximum(jp, jn) * res + S.oy
        ry = (ly - y) / dy[cc]
    rx = np.where(ip != inn, rx, -np.inf)
    ry = np.where(jp != jn, ry, -np.inf)
    face = (ry > rx).astype(np.int32)  # 0: crossed an x-line (x-face), 1: a y-line
    r0 = np.clip(np.maximum(rx, ry), rs[kk], rs[kk + 1])
    # runs per column
    counts = np.bincount(cc, minlength=W)
    R = int(counts.max()) + 1
    run_r0 = np.full((W, R), np.inf)
    run_key = np.zeros((W, R), np.int64)
    run_face = np.zeros((W, R), np.int32)
    run_r0[:, 0] = 0.0
    run_key[:, 0] = keys[:, 0]
    start = np.concatenate([[0], np.cumsum(counts)[:-1]])
    pos = np.arange(len(cc)) - start[cc] + 1
    run_r0[cc, pos] = r0
    run_key[cc, pos] = keys[cc, kk + 1]
    run_face[cc, pos] = face
    run_prev = np.zeros((W, R), np.int64)
    run_prev[:, 1:] = run_key[:, :-1]
    run_prev[:, 0] = run_key[:, 0]
    run_r1 = np.full((W, R), rmax)
    run_r1[:, :-1] = np.minimum(run_r0[:, 1:], rmax)
    # per pixel first hit
    hit_r = np.full((H, W), np.inf)
    hit_mat = np.zeros((H, W), np.int32)
    hit_face = np.full((H, W), -1, np.int32)
    hit_key = np.zeros((H, W), np.int64)
    hit_prev = np.zeros((H, W), np.int64)
    todo = np.ones((H, W), bool)
    with np.errstate(divide="ignore", invalid="ignore"):
        for ri in range(R):
            valid_col = np.isfinite(run_r0[:, ri])
            if not valid_col.any() or not todo.any():
                break
            key = run_key[:, ri]
            r0c, r1c = run_r0[:, ri], run_r1[:, ri]
            h0 = ch + s * r0c[None, :]
            best = np.full((H, W), np.inf)
            bmat = np.zeros((H, W), np.int32)
            bface = np.full((H, W), -1, np.int32)
            for q in range(4):
                L = lo[key, q][None, :]
                U = hi[key, q][None, :]
                M = mat[key, q][None, :]
                front = (h0 >= L) & (h0 <= U) & (ri > 0)
                rup = np.where((s > 0) & (h0 < L), (L - ch) / s, np.inf)
                rdn = np.where((s < 0) & (h0 > U), (U - ch) / s, np.inf)
                rh = np.where(front, r0c[None, :], np.minimum(rup, rdn))
                fc = np.where(front, run_face[:, ri][None, :], np.where(rup < rdn, 3, 2))
                ok = (rh <= r1c[None, :]) & (rh < best)
                best = np.where(ok, rh, best)
                bmat = np.where(ok, M, bmat)
                bface = np.where(ok, fc, bface)
            got = todo & np.isfinite(best) & valid_col[None, :]
            hit_r[got] = best[got]
            hit_mat[got] = bmat[got]
            hit_face[got] = bface[got]
            hit_key[got] = np.broadcast_to(key[None, :], (H, W))[got]
            hit_prev[got] = np.broadcast_to(run_prev[:, ri][None, :], (H, W))[got]
            todo &= ~got
    return dict(r=hit_r, mat=hit_mat, face=hit_face, key=hit_key, prev=hit_prev, s=s, dx=dx, dy=dy, b=b)


# ----------------------------------------------------------------------------- shading
def env_colour(S, dxp, dyp, dz, ch, seed_extra=0):
    """Outdoor radiance (linear) along world directions (planar unit dxp, dyp; dz = slope)."""
    o = S.outdoor
    phi = np.arctan2(dyp, dxp)
    e = np.arctan(dz)
    out = np.zeros((*phi.shape, 3))
    sky_lo, sky_hi = np.array([0.92, 0.95, 1.0]), np.array([0.45, 0.62, 0.92])
    t = np.clip(e / 0.6, 0, 1)[..., None]
    sky = sky_lo * (1 - t) + sky_hi * t
    cl = np.clip((fbm(phi * 4 + 10, e * 12, o["seed"]) - 0.5) * 3, 0, 1)[..., None]
    sky = sky * (1 - cl) + np.array([1.0, 1.0, 1.0]) * cl
    skyline = 0.02 + (
        0.12 * fbm(phi * 6, np.zeros_like(phi), o["seed"] + 5)
        if o["trees"]
        else 0.10 * cell_hash(np.floor(phi * 8), 0, o["seed"] + 3)
    )
    dist = np.where(e < -1e-3, (ch + 0.2) / np.maximum(-np.tan(e), 1e-3), 100.0)
    gx, gy = dist * np.cos(phi), dist * np.sin(phi)
    grass = o["grass"] * (0.75 + 0.35 * fbm(gx * 0.7, gy * 0.7, o["seed"] + 9))[..., None]
    fade = np.clip(dist / 60.0, 0, 1)[..., None]
    grass = grass * (1 - fade) + np.array([0.6, 0.65, 0.6]) * fade
    if o["trees"]:
        obj = np.array([0.18, 0.26, 0.12]) * (0.7 + 0.5 * fbm(phi * 40, e * 40, o["seed"] + 11))[..., None]
    else:
        obj = (
            np.array([0.62, 0.58, 0.55]) * (0.8 + 0.3 * cell_hash(np.floor(phi * 8), 1, o["seed"]))[..., None]
        )
        winrow = (np.mod(e * 60, 1) < 0.3) & (np.mod(phi * 80, 1) < 0.4)
        obj = np.where(winrow[..., None], obj * 0.5, obj)
    out = np.where((e > skyline)[..., None], sky, np.where((e > -1e-3)[..., None], obj, grass))
    return out * o["sun"]


def shade(S, tr, x, y, ch, yaw):
    H, W = tr["r"].shape
    r = np.where(np.isfinite(tr["r"]), tr["r"], 50.0)
    mat, face, key, prev, s = tr["mat"], tr["face"], tr["key"], tr["prev"], tr["s"]
    dx = np.broadcast_to(tr["dx"][None, :], (H, W))
    dy = np.broadcast_to(tr["dy"][None, :], (H, W))
    px, py, pz = x + r * dx, y + r * dy, ch + s * r
    col = np.zeros((H, W, 3))
    emis = np.zeros((H, W, 3))
    # normals
    nx = np.where(face == 0, -np.sign(dx), 0.0)
    ny = np.where(face == 1, -np.sign(dy), 0.0)
    nz = np.where(face == 2, 1.0, np.where(face == 3, -1.0, 0.0))
    res = S.res
    # smooth normals for map surfaces (walls, doors, windows)
    mapsurf = (face <= 1) & ((mat == M_WALL) | (mat == M_DOOR) | (mat == M_GLASS))
    if mapsurf.any():
        qx = (px[mapsurf] - 0.6 * res * dx[mapsurf] - S.ox) / res - 0.5
        qy = (py[mapsurf] - 0.6 * res * dy[mapsurf] - S.oy) / res - 0.5
        gx_ = ndi.map_coordinates(S.nrm_x, [qy, qx], order=1, mode="nearest")
        gy_ = ndi.map_coordinates(S.nrm_y, [qy, qx], order=1, mode="nearest")
        mag = np.hypot(gx_, gy_)
        good = (mag > 1e-3) & ((gx_ * dx[mapsurf] + gy_ * dy[mapsurf]) < 0)
        sx, sy = nx[mapsurf], ny[mapsurf]
        sx = np.where(good, gx_ / np.maximum(mag, 1e-9), sx)
        sy = np.where(good, gy_ / np.maximum(mag, 1e-9), sy)
        nx[mapsurf], ny[mapsurf] = sx, sy
    along = np.where(face == 0, py, px)  # coordinate along a vertical face
    along = np.where(face <= 1, -px * ny + py * nx, along)
    vert = face <= 1
    room = np.where(vert, S.key_room[prev], np.where(S.key_room[key] > 0, S.key_room[key], S.key_room[prev]))
    res = S.res

    # walls (incl. lintels, wall parts of windows)
    wm = mat == M_WALL
    for rk in np.unique(room[wm]):
        st = S.room_style[max(rk, 0)] or S.room_style[1]
        mm = wm & (room == rk)
        a, h = along[mm], pz[mm]
        sd = st["seed"]
        base = np.broadcast_to(st["wc"], (*a.shape, 3)).copy()
        if st["wall"] == "stripes":
            t = 0.5 + 0.5 * np.sin(2 * np.pi * a / st["period"])
            t = np.clip((t - 0.3) * 2.5, 0, 1)[:, None]
            base = st["wc"] * (1 - t) + st["wc2"] * t
        elif st["wall"] == "pattern":
            p = st["period"] * 1.5
            t = np.abs(np.sin(np.pi * a / p) * np.sin(np.pi * (h + 0.5 * p * (np.floor(a / p) % 2)) / p))
            t = (t > 0.6).astype(float) * 0.7 + 0.3 * t
            base = st["wc"] * (1 - 0.35 * t[:, None]) + st["wc2"] * 0.35 * t[:, None]
        elif st["wall"] == "wainscot":
            low = h < st["wain_h"]
            groove = np.mod(a, 0.12) < 0.012
            lowc = st["wlow"] * np.where(groove, 0.75, 1.0)[:, None]
            rail = np.abs(h - st["wain_h"]) < 0.025
            base = np.where(low[:, None], lowc, base)
            base = np.where(rail[:, None], st["wlow"] * 1.15, base)
        elif st["wall"] == "tiles":
            t = st["tile"]
            grout = (np.mod(a, t) < 0.006) | (np.mod(h, t) < 0.006)
            tc = st["wc"] * (0.94 + 0.08 * cell_hash(np.floor(a / t), np.floor(h / t), sd))[:, None]
            tiled = h < 1.5
            base = np.where((tiled & grout)[:, None], st["wc"] * 0.6, np.where(tiled[:, None], tc, st["wc2"]))
        base = (
            base
            * (0.96 + 0.06 * fbm(a * 3, h * 3, sd))[:, None]
            * (0.97 + 0.05 * vnoise(a * 60, h * 60, sd + 1))[:, None]
        )
        if st["skirting"]:
            sk = h < st["skirt_h"]
            base = np.where(
                sk[:, None], st["skirt_col"] * np.where(h > st["skirt_h"] - 0.012, 1.1, 1.0)[:, None], base
            )
        col[mm] = base
    # window sills (wall just below the glass): lighter ledge
    wk = (key >= S.k_win0) & (key < S.k_furn0) & wm
    if wk.any():
        widx = key[wk] - S.k_win0 + 1
        ledge = (pz[wk] < S.sill[widx]) & (pz[wk] > S.sill[widx] - 0.04)
        c = col[wk]
        c[ledge] = np.array([0.92, 0.92, 0.9])
        col[wk] = c

    # doors
    dm = mat == M_DOOR
    for k in np.unique(key[dm]):
        d = S.door_info[k - S.k_door0]
        mm = dm & (key == k)
        h = pz[mm]
        cx_ = px[mm] if d["along_x"] else py[mm]
        a = cx_ - d["a0"]
        wd = d["width"]
        fw = d["frame_w"] if d["frame"] else 0.0
        dh = S.door_h[k - S.k_door0 + 1]
        end_face = face[mm] == (1 if not d["along_x"] else 0)
        c = np.broadcast_to(d["col"], (*h.shape, 3)).copy()
        # leaf coordinates
        la = np.clip(a - fw, 0, None)
        lw = max(wd - 2 * fw, 0.2)
        if d["handle_side"]:
            la = lw - la
        lh = h
        ltop = dh - fw
        if d["style"] == "panel":
            rails = (
                np.linspace(0.18, ltop - 0.14, d["npanels"] // 2 + 2)
                if d["npanels"] > 2
                else np.array([0.2, 1.0, ltop - 0.14])
            )
            ncols = 2 if d["npanels"] == 4 and lw > 0.7 else 1
            st_w = 0.12
            shade_ = np.ones_like(h)
            pw = (lw - st_w * (ncols + 1)) / ncols
            for ci in range(ncols):
                x0 = st_w + ci * (pw + st_w)
                x1 = x0 + pw
                for ri in range(len(rails) - 1):
                    y0, y1 = rails[ri] + (0.06 if ri > 0 else 0), rails[ri + 1] - 0.06
                    if y1 - y0 < 0.1:
                        continue
                    inside = (la > x0) & (la < x1) & (lh > y0) & (lh < y1)
                    dl_, dr_, db, dt = la - x0, x1 - la, lh - y0, y1 - lh
                    bev = 0.025
                    e = np.minimum.reduce([dl_, dr_, db, dt])
                    sh = np.where(e > bev, 0.96, np.where((dt == e) | (dl_ == e), 1.12, 0.82))
                    shade_ = np.where(inside, sh, shade_)
            c = c * shade_[:, None]
        elif d["style"] == "wood" or d["style"] == "flush_dark":
            g = np.sin(la * 90 + 5 * fbm(la * 6, lh * 0.7, 7)) * 0.5 + 0.5
            c = c * (0.86 + 0.14 * g + 0.1 * (fbm(la * 20, lh * 2, 8) - 0.5))[:, None]
        c = c * (0.97 + 0.05 * vnoise(la * 40, lh * 40, 3))[:, None]
        # handle
        hx = 0.07 if not d["knob"] else 0.065
        if d["knob"]:
            hd = np.hypot(la - (lw - hx), lh - 1.0) < 0.03
        else:
            plate = (np.abs(la - (lw - hx)) < 0.018) & (np.abs(lh - 1.0) < 0.08)
            lever = (la > lw - hx - 0.12) & (la < lw - hx) & (np.abs(lh - 1.03) < 0.012)
            hd = plate | lever
        met = d["metal"][None, :] * (1.0 + 0.5 * (np.abs(lh - 1.03) < 0.005))[:, None]
        c = np.where(hd[:, None], met, c)
        # gap at bottom
        c = np.where((lh < 0.012)[:, None], c * 0.3, c)
        # frame
        if d["frame"]:
            fr = (a < fw) | (a > wd - fw) | (h > dh - fw) | end_face
            frc = d["frame_col"] * np.where((a < fw * 0.25) | (a > wd - fw * 0.25), 0.85, 1.0)[:, None]
            c = np.where(fr[:, None], frc, c)
        col[mm] = c

    # windows (glass, frames, curtains, blinds): partly emissive
    gm = mat == M_GLASS
    dz = s
    for k in np.unique(key[gm]):
        wi = S.win_info[k - S.k_win0]
        widx = k - S.k_win0 + 1
        mm = gm & (key == k)
        h = pz[mm]
        a = (px[mm] if wi["along_x"] else py[mm]) - wi["a0"]
        ww = wi["width"]
        sill, top = S.sill[widx], S.wtop[widx]
        if wi["over"]:
            g = (
                np.array([1.0, 1.0, 0.98])
                * wi["gain"]
                * 1.6
                * (0.95 + 0.05 * (h - sill) / (top - sill))[:, None]
            )
        else:
            g = env_colour(S, dx[mm], dy[mm], dz[mm], ch) * wi["gain"]
        g = g * np.array([0.94, 1.0, 0.97]) + 0.04
        e = g
        c = np.zeros_like(g)
        fw = wi["frame_w"]
        frame = (a < fw) | (a > ww - fw) | (h < sill + fw) | (h > top - fw)
        if wi["mullion"]:
            frame |= np.abs(a - ww / 2) < fw * 0.6
        if wi["transom"]:
            frame |= np.abs(h - (sill + 0.7 * (top - sill))) < fw * 0.5
        if wi["cover"] == "curtain":
            cur = (a < wi["cl"] * ww) | (a > ww * (1 - wi["cr"]))
            fold = 0.75 + 0.25 * np.sin(2 * np.pi * a / 0.11)
            curc = wi["ccol"] * fold[:, None]
            c = np.where(cur[:, None], curc, c)
            e = np.where(cur[:, None], curc * 0.5 * min(wi["gain"], 2.0), e)
            frame &= ~cur
        elif wi["cover"] == "blind":
            bl = h > top - wi["bcover"] * (top - sill)
            slat = 0.8 + 0.25 * np.sin(2 * np.pi * h / wi["slat"])
            bc = wi["bcol"] * slat[:, None]
            bar = bl & (h < top - wi["bcover"] * (top - sill) + 0.03)
            bc = np.where(bar[:, None], wi["bcol"] * 0.7, bc)
            c = np.where(bl[:, None], bc, c)
            e = np.where(bl[:, None], bc * 0.6 * min(wi["gain"], 2.0), e)
            frame &= ~bl
        c = np.where(frame[:, None], wi["frame_col"], c)
        e = np.where(frame[:, None], 0.0, e)
        col[mm] = c
        emis[mm] = e

    # floors
    fm = mat == M_FLOOR
    for rk in np.unique(room[fm]):
        st = S.room_style[max(rk, 0)] or S.room_style[1]
        mm = fm & (room == rk)
        X, Y = px[mm], py[mm]
        sd = st["seed"]
        if st["floor"] == "carpet":
            c = (
                st["fc"]
                * (0.88 + 0.12 * fbm(X * 2, Y * 2, sd))[:, None]
                * (0.9 + 0.2 * vnoise(X * 150, Y * 150, sd + 2))[:, None]
            )
        elif st["floor"] == "wood":
            u_, w_ = (X, Y) if st["plank_x"] else (Y, X)
            pi_ = np.floor(w_ / st["plank_w"])
            off = cell_hash(pi_, 0, sd) * st["plank_l"]
            qi = np.floor((u_ + off) / st["plank_l"])
            var = 0.8 + 0.35 * cell_hash(pi_, qi, sd + 1)
            grain = 0.9 + 0.1 * np.sin(u_ * 25 + 8 * fbm(u_ * 0.8, w_ * 12, sd + 3))
            seam = (np.mod(w_, st["plank_w"]) < 0.006) | (np.mod(u_ + off, st["plank_l"]) < 0.006)
            c = st["fc"] * (var * grain * np.where(seam, 0.55, 1.0))[:, None]
        elif st["floor"] == "tiles":
            t = st["ftile"]
            ti, tj = np.floor(X / t), np.floor(Y / t)
            grout = (np.mod(X, t) < 0.008) | (np.mod(Y, t) < 0.008)
            base = np.where(((ti + tj) % 2 == 0)[:, None] | (not st["checker"]), st["fc"], st["fc2"])
            c = (
                base
                * (0.93 + 0.1 * cell_hash(ti, tj, sd))[:, None]
                * (0.95 + 0.08 * fbm(X * 5, Y * 5, sd + 4))[:, None]
            )
            c = np.where(grout[:, None], st["fc"] * 0.55, c)
        else:
            c = st["fc"] * (0.9 + 0.12 * fbm(X * 1.5, Y * 1.5, sd))[:, None]
            speck = vnoise(X * 90, Y * 90, sd + 5) > 0.8
            c = np.where(speck[:, None], c * 0.8, c)
        col[mm] = c

    # ceilings and lamps
    cm = mat == M_CEIL
    for rk in np.unique(room[cm]):
        st = S.room_style[max(rk, 0)] or S.room_style[1]
        mm = cm & (room == rk)
        X, Y = px[mm], py[mm]
        c = st["cc"] * (0.97 + 0.04 * fbm(X * 2, Y * 2, st["seed"] + 7))[:, None]
        e = np.zeros_like(c)
        for lp in st["lamps"]:
            if st["lamp_sq"]:
                lamp = (np.abs(X - lp[0]) < st["lamp_r"] * 1.6) & (np.abs(Y - lp[1]) < st["lamp_r"])
            else:
                lamp = np.hypot(X - lp[0], Y - lp[1]) < st["lamp_r"]
            rim = np.hypot(X - lp[0], Y - lp[1]) < st["lamp_r"] * 1.15
            c = np.where(rim[:, None], np.array([0.8, 0.8, 0.8]), c)
            e = np.where(lamp[:, None], np.array([3.0, 2.8, 2.4]) if st["lamp_on"] else 0.0, e)
            c = np.where(lamp[:, None], np.array([0.95, 0.95, 0.95]), c)
        col[mm] = c
        emis[mm] = e

    # furniture
    um = mat == M_FURN
    for k in np.unique(key[um]):
        fi = S.furn_info[k - S.k_furn0 + 1]
        mm = um & (key == k)
        h, a = pz[mm], along[mm]
        c = np.broadcast_to(fi["col"], (*h.shape, 3)).copy()
        c = c * (0.93 + 0.1 * fbm(a * 4, h * 4, fi["seed"]))[:, None]
        if fi["drawers"]:
            line = (np.mod(h, 0.3) < 0.01) & vert[mm]
            c = np.where(line[:, None], c * 0.45, c)
            knob = (np.mod(h, 0.3) > 0.14) & (np.mod(h, 0.3) < 0.17) & (np.mod(a, 0.45) < 0.04) & vert[mm]
            c = np.where(knob[:, None], np.array([0.7, 0.7, 0.7]), c)
        top = face[mm] == 2
        c = np.where(top[:, None], c * 1.08, c)
        col[mm] = c

    # outdoor ground through open doors / beyond map, and sky
    om = mat == M_GROUND
    if om.any():
        X, Y = px[om], py[om]
        col[om] = S.outdoor["grass"] * (0.75 + 0.35 * fbm(X * 0.7, Y * 0.7, S.outdoor["seed"] + 9))[:, None]
    nm = mat == M_NONE
    if nm.any():
        emis[nm] = env_colour(S, dx[nm], dy[nm], s[nm], ch) * 1.5

    # lighting
    light = np.zeros((H, W, 1))
    lit = (mat != M_NONE) & (mat != M_GLASS)
    orient = np.where(face <= 1, S.orient[0] * nx * nx + S.orient[1] * ny * ny, np.where(face == 2, 1.0, 0.8))
    amb_room = np.array([(st["amb"] if st else 0.45) for st in S.room_style])
    amb = amb_room[np.clip(room, 0, None)]
    amb = np.where(mat == M_GROUND, 1.3, amb)
    # ambient occlusion
    ao = np.ones((H, W))
    edt = S.edt_obst
    Hm, Wm = edt.shape
    floorish = mat == M_FLOOR
    if floorish.any():
        ii = np.clip(((px - S.ox) / res).astype(int), 0, Wm - 1)
        jj = np.clip(((py - S.oy) / res).astype(int), 0, Hm - 1)
        d = edt[jj, ii]
        ao = np.where(floorish, 1 - 0.45 * np.exp(-np.maximum(d - 0.02, 0) / 0.12), ao)
    wallish = (mat == M_WALL) | (mat == M_DOOR) | (mat == M_FURN)
    ao = np.where(wallish & vert, ao * (1 - 0.35 * np.exp(-pz / 0.12)), ao)
    ao = np.where((mat == M_WALL) & vert, ao * (1 - 0.3 * np.exp(-np.maximum(S.Hc - pz, 0) / 0.15)), ao)
    # corners: clearance just in front of the wall
    if (wallish & vert).any():
        qx, qy = px + nx * 0.1, py + ny * 0.1
        ii = np.clip(((qx - S.ox) / res).astype(int), 0, Wm - 1)
        jj = np.clip(((qy - S.oy) / res).astype(int), 0, Hm - 1)
        d = S.edt_occ[jj, ii]
        ao = np.where(wallish & vert, ao * (1 - 0.35 * np.clip(1 - d / 0.1, 0, 1)), ao)
    ao = np.where(
        mat == M_CEIL,
        ao
        * (
            1
            - 0.25
            * np.clip(
                1
                - S.edt_occ[
                    np.clip(((py - S.oy) / res).astype(int), 0, Hm - 1),
                    np.clip(((px - S.ox) / res).astype(int), 0, Wm - 1),
                ]
                / 0.25,
                0,
                1,
            )
        ),
        ao,
    )
    light[..., 0] = amb * orient * ao
    # lamps of the context room
    direct = np.zeros((H, W))
    for rk in np.unique(room[lit]):
        st = S.room_style[max(rk, 0)]
        if not st or not st["lamp_on"]:
            continue
        mm = lit & (room == rk)
        for lp in st["lamps"]:
            lx, ly, lz = lp[0] - px[mm], lp[1] - py[mm], lp[2] - pz[mm]
            dd = np.sqrt(lx * lx + ly * ly + lz * lz) + 1e-6
            lam = np.clip((nx[mm] * lx + ny[mm] * ly + nz[mm] * lz) / dd, 0, 1)
            direct[mm] += st["lamp_I"] * lam / (1 + (dd / 1.8) ** 2)
    light[..., 0] += direct * ao
    tint = S.lamp_tint
    img = col * light * tint + emis
    return img


# ----------------------------------------------------------------------------- path
def plan_route(S, rng, n_frames, dt=0.1):
    res = S.res
    trav_domain = (S.rooms > 0).copy()
    interior_doors = []
    for k, d in enumerate(S.door_info):
        if not d["ext"] and len(d["adj"]) >= 2:
            trav_domain |= S.dl == (k + 1)
            interior_doors.append(k)
    trav = trav_domain & (S.edt_obst >= 0.34)
    lab, n = ndi.label(trav, np.ones((3, 3)))
    if n == 0:
        raise RuntimeError("no traversable space")
    sizes = np.bincount(lab.ravel())
    sizes[0] = 0
    comp = lab == np.argmax(sizes)
    Hm, Wm = comp.shape
    idx = -np.ones(comp.shape, np.int64)
    cells = np.argwhere(comp)
    idx[comp] = np.arange(len(cells))
    rows, cols_, w = [], [], []
    clear = S.edt_obst
    for dj, di in [(0, 1), (1, 0), (1, 1), (1, -1)]:
        comp.copy()
        np.zeros_like(comp)
        sj = slice(max(dj, 0), Hm + min(dj, 0))
        si = slice(max(di, 0), Wm + min(di, 0))
        tj = slice(max(-dj, 0), Hm + min(-dj, 0))
        ti = slice(max(-di, 0), Wm + min(-di, 0))
        both = comp[tj, ti] & comp[sj, si]
        src = idx[tj, ti][both]
        dst = idx[sj, si][both]
        cl = np.minimum(clear[tj, ti][both], clear[sj, si][both])
        cost = math.hypot(dj, di) * res * (1 + 0.25 / np.maximum(cl - 0.25, 0.05))
        rows += [src, dst]
        cols_ += [dst, src]
        w += [cost, cost]
    G = csr_matrix(
        (np.concatenate(w), (np.concatenate(rows), np.concatenate(cols_))), shape=(len(cells),) * 2
    )

    def cell_xy(c):
        return np.array([S.ox + (c[1] + 0.5) * res, S.oy + (c[0] + 0.5) * res])

    def path(a, b):
        _, pred = dijkstra(G, indices=idx[tuple(a)], return_predecessors=True)
        t = idx[tuple(b)]
        out = []
        while t >= 0:
            out.append(cells[t])
            t = pred[t]
        return np.array(out[::-1])

    room_of = S.rooms
    rooms_in = [k for k in range(1, S.nrooms + 1) if (comp & (room_of == k)).sum() * res * res > 2.0]
    doors_ok = [
        k
        for k in interior_doors
        if (comp & (S.dl == k + 1)).any() and sum(r in rooms_in for r in S.door_info[k]["adj"]) >= 2
    ]
    win_rooms = {}
    for k, _wi in enumerate(S.win_info):
        ring = ndi.binary_dilation(S.wl == k + 1, np.ones((7, 7)))
        for rk in set(np.unique(room_of[ring]).tolist()) - {0}:
            win_rooms.setdefault(rk, []).append(k)
    # start in a room with a window and a door, if possible
    cand_rooms = [r for r in rooms_in if any(r in S.door_info[d]["adj"] for d in doors_ok)]
    big = [r for r in cand_rooms if S.room_style[r]["area"] >= 8.0]
    pref = [r for r in big if r in win_rooms] or big or cand_rooms or rooms_in
    cur_room = pref[rng.integers(len(pref))]

    def xy_of(cells_):
        return (cells_[:, ::-1] + 0.5) * res + np.array([S.ox, S.oy])

    def pick_near(cands, ref, scale):
        """a candidate cell, preferring ones near ref (exp(-d/scale) weights)."""
        d = np.hypot(*(xy_of(cands) - ref).T)
        w = np.exp(-(d - d.min()) / scale)
        return cands[rng.choice(len(cands), p=w / w.sum())]

    # start 1.5-4 m from one of the room's doors
    room_doors = [d for d in doors_ok if cur_room in S.door_info[d]["adj"]]
    pool = np.argwhere(comp & (room_of == cur_room) & (clear > 0.45))
    if len(pool) == 0:
        pool = np.argwhere(comp & (room_of == cur_room))
    if room_doors:
        dcen = S.door_info[room_doors[rng.integers(len(room_doors))]]["centre"]
        dd = np.hypot(*(xy_of(pool) - dcen).T)
        sel = pool[(dd > 1.5) & (dd < 3.5)]
        pool = sel if len(sel) else pool
    pos = pool[rng.integers(len(pool))]
    events = [("start", pos)]
    here = cell_xy(pos)
    last_door = None
    looked = set()
    total = 0.0
    while total < 20.0 and len(events) < 40:
        if (
            cur_room in win_rooms
            and cur_room not in looked
            and rng.random() < (0.35 if len(events) == 1 else 0.6)
        ):
            looked.add(cur_room)
            wks = win_rooms[cur_room]
            wd = np.array([np.hypot(*(S.win_info[k]["centre"] - here)) for k in wks])
            wk = wks[int(np.argmin(wd + rng.uniform(0, 1.5, len(wd))))]
            wc = S.win_info[wk]["centre"]
            xy = np.argwhere(comp & (room_of == cur_room))
            dist = np.hypot(*(xy_of(xy) - wc).T)
            ok = xy[(dist > 0.9) & (dist < 2.2)]
            if len(ok):
                vp = pick_near(ok, here, 0.7)
                events.append(("goto", vp))
                events.append(("look", wc))
                total += np.hypot(*(cell_xy(vp) - here)) + 1.5
                here = cell_xy(vp)
        opts = [d for d in doors_ok if cur_room in S.door_info[d]["adj"] and d != last_door] or [
            d for d in doors_ok if cur_room in S.door_info[d]["adj"]
        ]
        if not opts:
            break
        dist = np.array([np.hypot(*(S.door_info[d]["centre"] - here)) for d in opts])
        area_next = np.array(
            [
                max([S.room_style[r]["area"] for r in S.door_info[d]["adj"] if r != cur_room] or [1.0])
                for d in opts
            ]
        )
        w = np.exp(-(dist - dist.min()) / 2.0) * np.sqrt(np.minimum(area_next, 30.0))
        dk = opts[rng.choice(len(opts), p=w / w.sum())]
        dcells = np.argwhere(comp & (S.dl == dk + 1))
        dc = dcells[np.argmax(clear[tuple(dcells.T)])]
        events.append(("goto", dc))
        total += np.hypot(*(cell_xy(dc) - here))
        nxt = [r for r in S.door_info[dk]["adj"] if r != cur_room and r in rooms_in]
        nxt = nxt[rng.integers(len(nxt))] if nxt else cur_room
        xy = np.argwhere(comp & (room_of == nxt) & (clear > 0.45))
        if len(xy) == 0:
            xy = np.argwhere(comp & (room_of == nxt))
        dist = np.hypot(*(xy_of(xy) - cell_xy(dc)).T)
        ok = xy[(dist > 1.0) & (dist < 2.8)]
        if len(ok) == 0:
            ok = xy
        tgt = ok[rng.integers(len(ok))]
        events.append(("goto", tgt))
        total += np.hypot(*(cell_xy(tgt) - cell_xy(dc)))
        here = cell_xy(tgt)
        if rng.random() < 0.25:  # turn around to look back at the door
            events.append(("look", S.door_info[dk]["centre"]))
            total += 1.5
        last_door = dk
        cur_room = nxt

    # build a list of segments: drive polylines and look-turns
    segs = []
    cur = events[0][1]
    poly = [cell_xy(cur)]
    for ev in events[1:]:
        if ev[0] == "goto":
            p = path(cur, ev[1])
            if len(p) > 1:
                poly += [cell_xy(c) for c in p[1:]]
            cur = ev[1]
        else:
            if len(poly) > 1:
                segs.append(("drive", np.array(poly)))
            segs.append(("look", np.asarray(ev[1])))
            poly = [cell_xy(cur)]
    if len(poly) > 1:
        segs.append(("drive", np.array(poly)))
    return segs


def edt_at(S, xy):
    res = S.res
    g = (xy - np.array([S.ox, S.oy])) / res - 0.5
    return ndi.map_coordinates(S.edt_obst, [g[:, 1], g[:, 0]], order=1, mode="nearest")


def smooth_poly(S, poly, step=0.02):
    d = np.hypot(*np.diff(poly, axis=0).T)
    sarc = np.concatenate([[0], np.cumsum(d)])
    if sarc[-1] < 0.05:
        return poly[:1]
    n = max(int(sarc[-1] / step), 2)
    ss = np.linspace(0, sarc[-1], n)
    P = np.stack([np.interp(ss, sarc, poly[:, 0]), np.interp(ss, sarc, poly[:, 1])], 1)
    for sigma in (0.35, 0.25, 0.15, 0.08, 0.0):
        if sigma == 0:
            Q = P
            break
        Q = np.stack([ndi.gaussian_filter1d(P[:, k], sigma / step, mode="nearest") for k in range(2)], 1)
        Q[0], Q[-1] = P[0], P[-1]
        if edt_at(S, Q).min() >= 0.31:
            break
    return Q


def make_trajectory(S, segs, rng, n_frames, dt=0.1):
    poses = []
    yaw = None
    x, y = None, None
    wmax = rng.uniform(0.8, 1.2)

    def rotate_to(target_yaw):
        nonlocal yaw
        dyaw = (target_yaw - yaw + np.pi) % (2 * np.pi) - np.pi
        if abs(dyaw) < 0.05:
            return
        T = max(abs(dyaw) / wmax * 1.15, 0.3)
        n = math.ceil(T / dt)
        y0 = yaw
        for k in range(1, n + 1):
            f = 0.5 - 0.5 * math.cos(math.pi * k / n)
            poses.append((x, y, y0 + dyaw * f, 0.0))
        yaw = y0 + dyaw

    for kind, data in segs:
        if len(poses) > n_frames + 5:
            break
        if kind == "drive":
            Q = smooth_poly(S, data)
            if len(Q) < 3:
                continue
            d = np.hypot(*np.diff(Q, axis=0).T)
            sarc = np.concatenate([[0], np.cumsum(d)])
            tang = np.unwrap(np.arctan2(np.gradient(Q[:, 1]), np.gradient(Q[:, 0])))
            tang = ndi.gaussian_filter1d(tang, 12, mode="nearest")
            kappa = np.abs(np.gradient(tang) / np.maximum(np.gradient(sarc), 1e-6))
            vbase = rng.uniform(0.35, 0.5)
            vmax = np.clip(np.sqrt(0.2 / np.maximum(kappa, 1e-3)), 0.22, vbase)
            vmax = ndi.minimum_filter1d(vmax, 25)
            if x is None:
                x, y, yaw = Q[0, 0], Q[0, 1], tang[0]
                poses.append((x, y, yaw, 0.0))
            else:
                rotate_to(tang[0])
            yaw_off = tang[0] - yaw  # keep continuity (unwrap)
            # arc-length stations at the speed profile, rescaled so that the segment
            # ends exactly on a frame (speeds stay within 0.2-0.5 m/s)
            st_ = [0.0]
            while st_[-1] < sarc[-1]:
                st_.append(st_[-1] + float(np.interp(st_[-1], sarc, vmax)) * dt)
            st_ = np.array(st_)
            if len(st_) > 2 and sarc[-1] / st_[-2] <= 0.5 / vbase:
                st_ = st_[:-1] * (sarc[-1] / st_[-2])
            else:
                st_ = st_ * (sarc[-1] / st_[-1])
            for sc in st_[1:]:
                if len(poses) >= n_frames + 5:
                    break
                v = 1.0
                x = float(np.interp(sc, sarc, Q[:, 0]))
                y = float(np.interp(sc, sarc, Q[:, 1]))
                yaw = float(np.interp(sc, sarc, tang)) - yaw_off
                poses.append((x, y, yaw, v))
        else:
            if x is None:
                continue
            tgt = data
            rotate_to(math.atan2(tgt[1] - y, tgt[0] - x))
            dwell = int(rng.uniform(0.6, 1.4) / dt)
            for k in range(dwell):
                poses.append((x, y, yaw + 0.06 * math.sin(2 * math.pi * k / dwell), 0.0))
    return np.array(poses)


# ----------------------------------------------------------------------------- camera
def camera_params(W=W_IMG, H=H_IMG):
    fx = (W / 2.0) / math.tan(math.radians(HFOV) / 2.0)
    return dict(width=W, height=H, fx=fx, fy=fx, cx=(W - 1) / 2.0, cy=float(H // 2))


def post(img_lin, rng, state, yaw_rate):
    """Linear HxWx3 radiance -> u8 sRGB with exposure, WB, vignette, blur, noise."""
    H, W, _ = img_lin.shape
    luma = img_lin @ np.array([0.3, 0.59, 0.11])
    target = 0.30 / max(np.percentile(luma, 60), 1e-3)
    state["exp"] = target if state.get("exp") is None else state["exp"] ** 0.75 * target**0.25
    e = state["exp"] * state["bias"] * math.exp(rng.normal(0, 0.03))
    img = img_lin * e * state["wb"]
    yy, xx = np.mgrid[0:H, 0:W]
    rr = ((xx - W / 2) ** 2 + (yy - H / 2) ** 2) / ((W / 2) ** 2 + (H / 2) ** 2)
    img = img * (1 - state["vig"] * rr)[..., None]
    img = np.clip(img, 0, None)
    img = img / (1 + 0.12 * img)  # mild shoulder
    img = np.clip(img * 1.12, 0, 1) ** (1 / 2.2)
    img = img.astype(np.float32)
    img = cv2.GaussianBlur(img, (0, 0), state["blur"])
    mb = abs(yaw_rate) * state["shutter"] * state["fx"]
    if mb > 1.0:
        n = int(min(round(mb), 9)) | 1
        k = np.zeros((n, n), np.float32)
        k[n // 2, :] = 1.0 / n
        img = cv2.filter2D(img, -1, k, borderType=cv2.BORDER_REFLECT)
    noise = rng.normal(0, 1, img.shape) * (state["noise"] / 255.0) * np.sqrt(0.3 + img)
    noise += rng.normal(0, 1, (*img.shape[:2], 1)) * (state["noise"] * 0.7 / 255.0)
    out = np.clip((img + noise) * 255 + 0.5, 0, 255).astype(np.uint8)
    if state["jpeg"]:
        _ok, buf = cv2.imencode(".jpg", out[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, state["jpeg"]])
        out = cv2.imdecode(buf, cv2.IMREAD_COLOR)[..., ::-1]
    return np.ascontiguousarray(out)


# ----------------------------------------------------------------------------- main
def generate(fp: Path, out: Path, n_frames: int, seed: int, ss: int = 2):
    rng = np.random.default_rng(seed)
    for _ in range(20):
        S = build_scene(fp, rng)
        S.orient = (rng.uniform(0.75, 0.95), rng.uniform(0.9, 1.05))
        S.lamp_tint = np.array([1.0, rng.uniform(0.88, 0.98), rng.uniform(0.72, 0.92)])
        try:
            segs = plan_route(S, rng, n_frames)
            poses = make_trajectory(S, segs, rng, n_frames)
        except (RuntimeError, ValueError, IndexError) as exc:
            print("retry:", exc)
            continue
        if len(poses) >= n_frames:
            break
        print("route too short", len(poses), "retrying")
    else:
        raise RuntimeError("could not plan a route")
    poses = poses[:n_frames]
    cam = camera_params()
    W, H, fx, fy, cx, cy = cam["width"], cam["height"], cam["fx"], cam["fy"], cam["cx"], cam["cy"]
    out.mkdir(parents=True, exist_ok=True)
    (out / "rgb").mkdir(exist_ok=True)
    (out / "labels").mkdir(exist_ok=True)
    meta = S.meta
    for name in ("map.yaml",):
        shutil.copy(fp / name, out / name)
    shutil.copy(fp / meta["image"], out / meta["image"])
    shutil.copy(fp / meta["labels"], out / meta["labels"])

    lut = np.zeros(16, np.uint8)
    lut[M_WALL], lut[M_DOOR], lut[M_GLASS] = S.wall_id, S.door_id, S.win_id
    lut[M_FLOOR], lut[M_CEIL] = FLOOR_ID, CEIL_ID
    state = dict(
        exp=None,
        bias=2 ** rng.normal(0, 0.3),
        wb=np.array([1 + rng.normal(0, 0.04), 1.0, 1 + rng.normal(0, 0.05)]),
        vig=rng.uniform(0.1, 0.35),
        blur=rng.uniform(0.35, 0.8),
        shutter=rng.uniform(0.01, 0.03),
        fx=fx,
        noise=rng.uniform(1.5, 4.5),
        jpeg=int(rng.choice([0, 70, 85, 92])),
    )
    labels_row = np.zeros((n_frames, W), np.uint8)
    ranges_c = np.zeros((n_frames, W))
    door_cells = [(d["cells"][:, ::-1] + 0.5) * S.res + np.array([S.ox, S.oy]) for d in S.door_info]
    yaw_rate = np.gradient(np.unwrap(poses[:, 2])) / 0.1
    look = np.zeros(n_frames, bool)
    nopen = 0
    for t in range(n_frames):
        x, y, yaw = poses[t, :3]
        open_mask = []
        for dc in door_cells:
            ddx = np.maximum(np.abs(dc[:, 0] - x) - S.res / 2, 0)
            ddy = np.maximum(np.abs(dc[:, 1] - y) - S.res / 2, 0)
            open_mask.append(np.hypot(ddx, ddy).min() <= 0.4)
        nopen += any(open_mask)
        prof = set_doors(S, open_mask)
        # label pass at native pixel centres
        tr = trace(S, prof, x, y, yaw, S.ch, W, H, fx, fy, cx, cy)
        lab = lut[tr["mat"]]
        # colour pass, ss x ss supersampled
        trs = trace(
            S,
            prof,
            x,
            y,
            yaw,
            S.ch,
            W * ss,
            H * ss,
            fx * ss,
            fy * ss,
            cx * ss + (ss - 1) / 2,
            cy * ss + (ss - 1) / 2,
        )
        img = shade(S, trs, x, y, S.ch, yaw)
        img = img.reshape(H, ss, W, ss, 3).mean((1, 3))
        rgb = post(img, rng, state, yaw_rate[t])
        Image.fromarray(rgb).save(out / "rgb" / f"{t:06d}.png")
        Image.fromarray(lab).save(out / "labels" / f"{t:06d}.png")
        cyr = round(cy)
        labels_row[t] = lab[cyr]
        ranges_c[t] = tr["r"][cyr]
        centre = np.abs(tr["b"]) < math.radians(10)
        lc, rc = lab[cyr][centre], tr["r"][cyr][centre]
        dw = np.isin(lc, [S.door_id, S.win_id]) & (rc >= 0.4) & (rc <= 3.0)
        look[t] = dw.mean() >= 0.5
    # sequence.npz
    stamps = 100.0 + np.arange(n_frames) * 0.1 + rng.uniform(-0.002, 0.002, n_frames)
    # odometry: integrate noisy body-frame increments, starting at zero
    odom = np.zeros((n_frames, 3))
    for t in range(1, n_frames):
        x0, y0, a0 = poses[t - 1, :3]
        x1, y1, a1 = poses[t, :3]
        c, s_ = math.cos(a0), math.sin(a0)
        ddx, ddy = c * (x1 - x0) + s_ * (y1 - y0), -s_ * (x1 - x0) + c * (y1 - y0)
        da = (a1 - a0 + np.pi) % (2 * np.pi) - np.pi
        ddx *= 1 + rng.normal(0, 0.02)
        ddy += rng.normal(0, 0.002)
        da = da * (1 + rng.normal(0, 0.02)) + rng.normal(0, 0.002)
        ao = odom[t - 1, 2]
        odom[t] = odom[t - 1] + [
            math.cos(ao) * ddx - math.sin(ao) * ddy,
            math.sin(ao) * ddx + math.cos(ao) * ddy,
            da,
        ]
    bearing = np.arctan2(cx - np.arange(W), fx).astype(np.float32)
    np.savez(
        out / "sequence.npz",
        stamp=stamps.astype(np.float64),
        odom=odom.astype(np.float64),
        bearing=bearing,
        label=labels_row.astype(np.uint8),
        range=np.full((n_frames, W), np.nan, np.float32),
        range_max=np.float32(4.5),
    )
    with open(out / "groundtruth.tum", "w") as f:
        for t in range(n_frames):
            yw = poses[t, 2]
            f.write(
                f"{stamps[t]:.6f} {poses[t, 0]:.6f} {poses[t, 1]:.6f} 0 0 0 "
                f"{math.sin(yw / 2):.9f} {math.cos(yw / 2):.9f}\n"
            )
    camyaml = dict(
        width=W,
        height=H,
        fx=float(fx),
        fy=float(fy),
        cx=float(cx),
        cy=float(cy),
        height_m=float(S.ch),
        depth_scale=1000,
        image_classes={FLOOR_ID: "floor", CEIL_ID: "ceiling"},
    )
    (out / "camera.yaml").write_text(yaml.safe_dump(camyaml, sort_keys=False))
    speed = np.hypot(*np.diff(poses[:, :2], axis=0).T) / 0.1
    info = dict(
        floorplan=str(fp),
        seed=seed,
        frames=n_frames,
        camera_height=S.ch,
        ceiling=S.Hc,
        look_door_window_fraction=float(look.mean()),
        frames_with_open_door=int(nopen),
        speed_moving_min=float(speed[speed > 0.01].min()),
        speed_max=float(speed.max()),
        min_clearance=float(edt_at(S, poses[:, :2]).min()),
        jpeg=state["jpeg"],
        rooms_visited=len(
            set(
                S.rooms[
                    ((poses[:, 1] - S.oy) / S.res).astype(int), ((poses[:, 0] - S.ox) / S.res).astype(int)
                ].tolist()
            )
            - {0}
        ),
        label_frac={int(k): float((labels_row == k).mean()) for k in np.unique(labels_row)},
    )
    (out / "gen_info.yaml").write_text(yaml.safe_dump(info, sort_keys=False))
    print(info)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("floorplan")
    ap.add_argument("out")
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--ss", type=int, default=2)
    a = ap.parse_args()
    generate(Path(a.floorplan), Path(a.out), a.frames, a.seed, a.ss)


if __name__ == "__main__":
    main()
