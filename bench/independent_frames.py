#!/usr/bin/env python
"""Independent SeDAR v1 sequence renderer (written from dataset-format.md only).

Usage: python bench/independent_frames.py FLOORPLAN_DIR OUT_DIR [--width 160] [--frames 300] [--seed 0]

Written by an outside tester in session 18 from the spec alone, importing no project
code on purpose (as bench/independent_sequences.py): RGB-only sequences with rgb/,
depth/ and labels/ frames from a renderer other than segmentation/render.py, for
bench/cross_renderer.py.

Column-wise DDA raycaster over the occupancy grid. Hit cells: occupied, or free cells
labelled door (rendered as closed door panels; door cells nearer than DOOR_OPEN_M to the
camera are treated as open so the robot can pass through). Appearance: per-surface
albedo with value-noise textures, Lambertian shading from a directional light + ambient,
distance falloff, wood-grain doors with a light frame and handle, windows with a sky /
outdoor gradient and a frame, tiled floor, ceiling with light panels; exposure, gamma,
vignetting, Gaussian blur, shot + read noise.
"""

import argparse
import shutil
from pathlib import Path

import numpy as np
import yaml
from PIL import Image
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

DOOR_OPEN_M = 0.5
CLEAR_M = 0.25


# ----------------------------------------------------------------------------- map
class Map:
    def __init__(self, d: Path):
        self.dir = d
        self.meta = yaml.safe_load((d / "map.yaml").read_text())
        img = np.array(Image.open(d / self.meta["image"]).convert("L")).astype(np.float64)
        if self.meta.get("negate", 0):
            img = 255 - img
        p = (255 - img) / 255.0
        self.occ = p > self.meta["occupied_thresh"]
        self.free = p < self.meta["free_thresh"]
        self.lab = np.array(Image.open(d / self.meta["labels"]))
        assert self.lab.shape == self.occ.shape
        self.res = float(self.meta["resolution"])
        self.ox, self.oy = float(self.meta["origin"][0]), float(self.meta["origin"][1])
        self.H, self.W = self.occ.shape
        cls = {int(k): str(v) for k, v in self.meta["classes"].items()}
        inv = {v: k for k, v in cls.items()}
        self.WALL, self.DOOR, self.WIN = inv.get("wall", -1), inv.get("door", -1), inv.get("window", -1)
        self.door = (self.lab == self.DOOR) & ~self.occ
        self.solid = self.occ | self.door  # what a ray stops at
        # solid grid indexed [i=x col, j=y from bottom]
        self.solid_xy = self.solid[::-1, :].T.copy()
        self.door_xy = self.door[::-1, :].T.copy()
        self.lab_xy = self.lab[::-1, :].T.copy()
        self.door_cc, _ = ndimage.label(self.door, structure=np.ones((3, 3)))
        dr, dc = np.nonzero(self.door)
        self.door_cells = (dr, dc, self.door_cc[dr, dc], *self.cell_centre(dr, dc))

    def open_doors_xy(self, x, y):
        """[i, j] mask of door cells of every door with a cell within DOOR_OPEN_M of (x, y)."""
        _dr, _dc, ids, cxs, cys = self.door_cells
        near = np.unique(ids[np.hypot(cxs - x, cys - y) < DOOR_OPEN_M])
        return np.isin(self.door_cc, near)[::-1, :].T

    def world_to_cell(self, x, y):
        i = np.floor((x - self.ox) / self.res).astype(int)
        j = np.floor((y - self.oy) / self.res).astype(int)
        return i, j  # image row = H-1-j, col = i

    def cell_centre(self, row, col):
        return self.ox + (col + 0.5) * self.res, self.oy + (self.H - row - 0.5) * self.res


# ------------------------------------------------------------------------- noise
class Noise:
    def __init__(self, rng, n=256):
        self.g = [rng.random((n, n)) for _ in range(4)]
        self.n = n

    def __call__(self, a, b, k=0):
        g, n = self.g[k], self.n
        a = np.asarray(a, float) % n
        b = np.asarray(b, float) % n
        a0 = np.floor(a).astype(int)
        b0 = np.floor(b).astype(int)
        fa = a - a0
        fb = b - b0
        fa = fa * fa * (3 - 2 * fa)
        fb = fb * fb * (3 - 2 * fb)
        a1 = (a0 + 1) % n
        b1 = (b0 + 1) % n
        v = (
            g[a0, b0] * (1 - fa) * (1 - fb)
            + g[a1, b0] * fa * (1 - fb)
            + g[a0, b1] * (1 - fa) * fb
            + g[a1, b1] * fa * fb
        )
        return v

    def fbm(self, a, b, k=0, oct=3):
        s, amp, tot = 0.0, 1.0, 0.0
        for o in range(oct):
            s = s + amp * self(a * 2**o + 17.3 * o, b * 2**o + 5.1 * o, k)
            tot += amp
            amp *= 0.5
        return s / tot


# ------------------------------------------------------------------------- path
def plan_path(m: Map, rng, n_frames, dt=0.1):
    clear = ndimage.distance_transform_edt(~m.occ) * m.res
    # inside: free cells not reachable from the map border when doors are closed
    open_nd = m.free & ~m.door
    lab_cc, _ = ndimage.label(open_nd)
    border = np.unique(np.concatenate([lab_cc[0], lab_cc[-1], lab_cc[:, 0], lab_cc[:, -1]]))
    outside = np.isin(lab_cc, border[border > 0])
    nav = (m.free | m.door) & ~outside & (clear > CLEAR_M + 0.07)
    cc, ncc = ndimage.label(nav, structure=np.ones((3, 3)))
    if ncc == 0:
        raise RuntimeError("no navigable space")
    big = np.argmax(np.bincount(cc.ravel())[1:]) + 1
    nav = cc == big
    # rooms: nav minus (dilated) doors
    rooms, _nrooms = ndimage.label(nav & ~ndimage.binary_dilation(m.door, iterations=2))
    idx = -np.ones(nav.shape, int)
    rr, cc_ = np.nonzero(nav)
    idx[rr, cc_] = np.arange(len(rr))
    rows, cols, w = [], [], []
    for dr, dc in [(0, 1), (1, 0), (1, 1), (1, -1)]:
        r2, c2 = rr + dr, cc_ + dc
        ok = (r2 >= 0) & (r2 < m.H) & (c2 >= 0) & (c2 < m.W)
        ok[ok] = nav[r2[ok], c2[ok]]
        a, b = idx[rr[ok], cc_[ok]], idx[r2[ok], c2[ok]]
        cl = 0.5 * (clear[rr[ok], cc_[ok]] + clear[r2[ok], c2[ok]])
        ww = np.hypot(dr, dc) * (1.0 + 0.6 / cl)
        rows += [a, b]
        cols += [b, a]
        w += [ww, ww]
    G = coo_matrix(
        (np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))), shape=(len(rr), len(rr))
    ).tocsr()
    room_of = rooms[rr, cc_]
    # start: a well-clear cell in a random room
    cand = np.nonzero(clear[rr, cc_] > 0.5)[0]
    cur = int(rng.choice(cand))
    need = n_frames * dt * 0.5 + 5  # metres of path, generous
    waypoints = [cur]
    total = 0.0
    while total < need:
        dist, pred = dijkstra(G, indices=cur, return_predecessors=True)
        geo = dist * m.res
        other = (
            (room_of != room_of[cur])
            & (room_of > 0)
            & np.isfinite(geo)
            & (geo > 3)
            & (geo < 12)
            & (clear[rr, cc_] > 0.45)
        )
        if not other.any():
            other = np.isfinite(geo) & (geo > 2) & (clear[rr, cc_] > 0.4)
        goal = int(rng.choice(np.nonzero(other)[0]))
        seg = [goal]
        while seg[-1] != cur:
            seg.append(pred[seg[-1]])
        seg = seg[::-1]
        waypoints += seg[1:]
        total += geo[goal]
        cur = goal
    wr, wc = rr[waypoints], cc_[waypoints]
    xs, ys = m.cell_centre(wr, wc)
    pts = np.stack([xs, ys], 1)
    # smooth: moving average, keep clear
    k = 7
    pad = np.concatenate([np.repeat(pts[:1], k, 0), pts, np.repeat(pts[-1:], k, 0)])
    ker = np.ones(2 * k + 1) / (2 * k + 1)
    sm = np.stack([np.convolve(pad[:, 0], ker, "valid"), np.convolve(pad[:, 1], ker, "valid")], 1)
    return sm, clear


def drive(path, rng, n_frames, dt=0.1):
    """Pure pursuit along path, speed 0.2-0.5 m/s, yaw rate <= 0.9 rad/s."""
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    s_path = np.concatenate([[0], np.cumsum(seg)])
    x, y = path[0]
    look = 0.6
    # initial heading toward lookahead
    j = np.searchsorted(s_path, look)
    th = np.arctan2(path[j, 1] - y, path[j, 0] - x)
    phase = rng.random() * 6.28
    poses = []
    s_cur = 0.0
    for t in range(n_frames):
        poses.append((x, y, th))
        # nearest path point ahead
        lo = np.searchsorted(s_path, s_cur - 0.5)
        hi = np.searchsorted(s_path, s_cur + 1.5)
        d = np.hypot(path[lo:hi, 0] - x, path[lo:hi, 1] - y)
        s_cur = s_path[lo + int(np.argmin(d))]
        j = min(np.searchsorted(s_path, s_cur + look), len(path) - 1)
        tx, ty = path[j]
        a = np.arctan2(ty - y, tx - x)
        err = (a - th + np.pi) % (2 * np.pi) - np.pi
        v = 0.35 + 0.15 * np.sin(0.25 * t * dt * 2 * np.pi / 3 + phase)
        v *= max(0.0, 1 - abs(err) / 1.2)
        v = float(np.clip(v, 0.2, 0.5))
        w = float(np.clip(2.0 * err, -0.9, 0.9))
        th = th + w * dt
        x = x + v * dt * np.cos(th)
        y = y + v * dt * np.sin(th)
    return np.array(poses)


# ------------------------------------------------------------------------- raycast
def raycast(m: Map, x, y, angles, max_r=30.0):
    """DDA per ray. Returns planar range r, hit cell (i, j), face axis (0: x-face, 1: y-face),
    step sign along the face axis."""
    gx, gy = (x - m.ox) / m.res, (y - m.oy) / m.res
    dx, dy = np.cos(angles), np.sin(angles)
    K = len(angles)
    i = np.full(K, int(np.floor(gx)))
    j = np.full(K, int(np.floor(gy)))
    sx = np.where(dx > 0, 1, -1)
    sy = np.where(dy > 0, 1, -1)
    with np.errstate(divide="ignore"):
        ddx = np.where(dx != 0, np.abs(1 / dx), np.inf)
        ddy = np.where(dy != 0, np.abs(1 / dy), np.inf)
    tx = np.where(dx > 0, (i + 1 - gx), (gx - i)) * ddx
    ty = np.where(dy > 0, (j + 1 - gy), (gy - j)) * ddy
    open_xy = m.open_doors_xy(x, y)
    done = np.zeros(K, bool)
    r = np.full(K, np.nan)
    hi = np.zeros(K, int)
    hj = np.zeros(K, int)
    face = np.zeros(K, int)
    maxc = max_r / m.res
    for _ in range(int(2 * maxc) + 4):
        act = ~done
        if not act.any():
            break
        stepx = act & (tx < ty)
        stepy = act & ~stepx
        t_hit = np.where(stepx, tx, ty)
        i = np.where(stepx, i + sx, i)
        j = np.where(stepy, j + sy, j)
        f = np.where(stepx, 0, 1)
        tx = np.where(stepx, tx + ddx, tx)
        ty = np.where(stepy, ty + ddy, ty)
        inb = (i >= 0) & (i < m.W) & (j >= 0) & (j < m.H)
        ic, jc = np.clip(i, 0, m.W - 1), np.clip(j, 0, m.H - 1)
        s = inb & m.solid_xy[ic, jc]
        # doors near the camera are open
        s &= ~open_xy[ic, jc]
        hit = act & s
        r[hit] = t_hit[hit] * m.res
        hi[hit] = i[hit]
        hj[hit] = j[hit]
        face[hit] = f[hit]
        done |= hit
        out = act & (~inb | (t_hit > maxc))
        done |= out
    return r, hi, hj, face


# ------------------------------------------------------------------------- render
class Style:
    def __init__(self, rng):
        def jit(c, s=12):
            return np.clip(np.array(c, float) + rng.normal(0, s, 3), 0, 255) / 255.0

        self.wall = jit(rng.choice([[214, 206, 190], [196, 205, 200], [225, 219, 205], [205, 190, 175]]))
        self.base = jit([90, 80, 72], 8)
        self.door = jit(rng.choice([[128, 84, 50], [150, 110, 70], [100, 66, 40]]), 10)
        self.frame = jit([235, 232, 225], 6)
        self.floor = jit(rng.choice([[150, 120, 90], [120, 120, 118], [165, 150, 130]]))
        self.ceil = jit([238, 238, 232], 5)
        self.light = np.array([np.cos(a := rng.uniform(0, 6.28)), np.sin(a)])  # horiz dir of light
        self.light_elev = rng.uniform(0.5, 1.0)
        self.ceiling_h = rng.uniform(2.55, 2.9)
        self.door_h = rng.uniform(2.0, 2.1)
        self.sill = rng.uniform(0.8, 0.9)
        self.win_top = rng.uniform(2.0, 2.2)
        self.exposure = rng.uniform(0.9, 1.1)


def render_frame(m: Map, st: Style, nz: Noise, cam, pose, rng):
    W, H, fx, fy, cx, cy, ch = (cam[k] for k in ("width", "height", "fx", "fy", "cx", "cy", "height_m"))
    x, y, th = pose
    u = np.arange(W)
    bearing = np.arctan2(cx - u, fx)
    ang = th + bearing
    r, hi, hj, face = raycast(m, x, y, ang)
    valid = np.isfinite(r)
    rr = np.where(valid, r, 30.0)
    zc = rr * np.cos(bearing)  # z-depth of the wall in each column
    v = np.arange(H)[:, None]
    # height of wall point seen at row v
    hgt = ch - (v - cy) / fy * zc[None, :]
    # hit point and tangent coordinate
    hx = x + rr * np.cos(ang)
    hy = y + rr * np.sin(ang)
    tcoord = np.where(face == 0, hy, hx)  # along-wall metres
    # outward normal (towards camera)
    sgx = np.sign(np.cos(ang))
    sgy = np.sign(np.sin(ang))
    nx = np.where(face == 0, -sgx, 0.0)
    ny = np.where(face == 1, -sgy, 0.0)
    ic, jc = np.clip(hi, 0, m.W - 1), np.clip(hj, 0, m.H - 1)
    cell_lab = m.lab_xy[ic, jc]
    is_door = m.door_xy[ic, jc] & valid
    open_xy = m.open_doors_xy(x, y)
    is_win = (cell_lab == m.WIN) & ~is_door & valid
    # along-wall tangent neighbours for frames
    tix = np.where(face == 0, 0, 1)
    tjy = np.where(face == 0, 1, 0)
    fr_local = (tcoord - np.where(face == 0, m.oy, m.ox)) / m.res
    frac = fr_local - np.floor(fr_local)  # position within the cell along tangent

    def nb(di):
        a = np.clip(ic + di * tix, 0, m.W - 1)
        b = np.clip(jc + di * tjy, 0, m.H - 1)
        return a, b

    a1, b1 = nb(1)
    a0, b0 = nb(-1)
    fw = 0.06 / m.res
    same_d_p = m.door_xy[a1, b1] & ~open_xy[a1, b1]
    same_d_m = m.door_xy[a0, b0] & ~open_xy[a0, b0]
    same_w_p = m.lab_xy[a1, b1] == m.WIN
    same_w_m = m.lab_xy[a0, b0] == m.WIN
    edge_d = ((~same_d_p) & (frac > 1 - fw)) | ((~same_d_m) & (frac < fw))
    edge_w = ((~same_w_p) & (frac > 1 - fw)) | ((~same_w_m) & (frac < fw))
    near_edge_d = ((~same_d_p) & (frac > 0.2)) | ((~same_d_m) & (frac < 0.8))  # handle side

    img = np.zeros((H, W, 3))
    lab = np.zeros((H, W), np.uint8)
    depth = np.zeros((H, W))
    # lambert for walls
    lam = 0.5 + 0.5 * np.maximum(0, (nx * st.light[0] + ny * st.light[1])) * np.cos(st.light_elev)
    lam = lam + 0.15 * (face == 1)  # faces differ a little
    fall = 1.0 / (1.0 + 0.03 * rr**2)
    shade_w = (lam * (0.45 + 0.55 * fall))[None, :]
    wall_reg = (hgt >= 0) & (hgt <= st.ceiling_h) & valid[None, :]
    T = np.broadcast_to(tcoord[None, :], (H, W))
    Hh = hgt
    tex = nz.fbm(T * 6.0, Hh * 6.0, 0) - 0.5
    wall_col = st.wall[None, None, :] * (1 + 0.12 * tex[..., None])
    base = Hh < 0.1
    wall_col = np.where(base[..., None], st.base[None, None, :], wall_col)
    # ceiling corner darkening
    ao = 1 - 0.15 * np.exp(-(st.ceiling_h - Hh) / 0.2) - 0.1 * np.exp(-Hh / 0.15)
    wall_rgb = wall_col * (shade_w * ao)[..., None]
    img[wall_reg] = wall_rgb[wall_reg]
    lab[wall_reg] = np.where(cell_lab[None, :] > 0, np.broadcast_to(cell_lab[None, :], (H, W)), 0)[wall_reg]
    lab[wall_reg & is_door[None, :]] = m.WALL  # above-door / door cells default wall, refined below
    lab[wall_reg & is_win[None, :]] = m.WALL
    # doors
    dreg = wall_reg & is_door[None, :] & (Hh <= st.door_h)
    grain = nz(T * 3.0, Hh * 60.0, 1) * 0.6 + nz(T * 40.0, Hh * 2.0, 2) * 0.4 - 0.5
    door_col = st.door[None, None, :] * (1 + 0.35 * grain[..., None])
    fr = (Hh > st.door_h - 0.06) | edge_d[None, :]
    door_col = np.where(fr[..., None], st.frame[None, None, :] * 0.92, door_col)
    handle = near_edge_d[None, :] & (np.abs(Hh - 1.0) < 0.03) & ~fr
    # handle ~ 0.08-0.14 m from the edge: approximate with frac window
    hpos = ((~same_d_p) & (frac > 1 - 3.2 * fw) & (frac < 1 - 1.6 * fw)) | (
        (~same_d_m) & (frac < 3.2 * fw) & (frac > 1.6 * fw)
    )
    handle = handle & hpos[None, :]
    door_col = np.where(handle[..., None], np.array([0.75, 0.72, 0.6])[None, None, :], door_col)
    door_rgb = door_col * shade_w[..., None]
    img[dreg] = door_rgb[dreg]
    lab[dreg] = m.DOOR
    # windows
    wreg = wall_reg & is_win[None, :] & (Hh >= st.sill) & (Hh <= st.win_top)
    elev = np.arctan2(cy - v, fy) * np.ones((1, W))
    sky = (
        np.array([0.62, 0.76, 0.95]) * (1 - np.clip(elev, 0, 1))[..., None]
        + np.array([0.92, 0.95, 0.98]) * np.clip(elev, 0, 1)[..., None]
    )
    ground = np.array([0.45, 0.52, 0.38]) * (1 + 0.3 * (nz(T * 4, Hh * 4, 3) - 0.5))[..., None]
    outdoor = np.where((elev > -0.02)[..., None], sky, ground)
    wfr = (Hh < st.sill + 0.05) | (Hh > st.win_top - 0.05) | edge_w[None, :]
    win_rgb = np.where(wfr[..., None], st.frame[None, None, :] * shade_w[..., None], outdoor * 1.25)
    img[wreg] = win_rgb[wreg]
    lab[wreg] = m.WIN
    # sill ledge (wall below)
    depth[wall_reg] = np.broadcast_to(zc[None, :], (H, W))[wall_reg]
    # floor / ceiling
    xcam = (u - cx) / fx
    below = (v > cy) & ~wall_reg
    above = (v < cy) & ~wall_reg
    with np.errstate(divide="ignore", invalid="ignore"):
        zf = np.where(v > cy, ch * fy / np.maximum(v - cy, 1e-6), 1.0)
        zce = np.where(v < cy, (st.ceiling_h - ch) * fy / np.maximum(cy - v, 1e-6), 1.0)
    cth, sth = np.cos(th), np.sin(th)

    # camera right vector = (sin th, -cos th)
    def world(z):
        px = x + z * cth + z * xcam[None, :] * sth
        py = y + z * sth - z * xcam[None, :] * cth
        return px, py

    zf_b = np.broadcast_to(zf, (H, W))
    zc_b = np.broadcast_to(zce, (H, W))
    fxw, fyw = world(zf_b)
    planar_f = zf_b * np.sqrt(1 + xcam[None, :] ** 2)
    tile = 0.45
    gu, gv = fxw / tile, fyw / tile
    grout = (np.abs(gu - np.round(gu)) < 0.03) | (np.abs(gv - np.round(gv)) < 0.03)
    ftex = nz.fbm(fxw * 5, fyw * 5, 2) - 0.5
    tid = (np.floor(gu) * 7 + np.floor(gv) * 13) % 5
    fcol = st.floor[None, None, :] * (1 + 0.15 * ftex[..., None] + 0.03 * (tid[..., None] - 2))
    fcol = np.where(grout[..., None], fcol * 0.7, fcol)
    fshade = (0.55 + 0.45 * np.sin(st.light_elev)) * (0.4 + 0.6 / (1 + 0.05 * planar_f**2))
    frgb = fcol * fshade[..., None]
    img[below] = frgb[below]
    lab[below] = 4
    depth[below] = zf_b[below]
    cxw, cyw = world(zc_b)
    planar_c = zc_b * np.sqrt(1 + xcam[None, :] ** 2)
    panel = ((cxw % 2.4) < 0.6) & ((cyw % 2.4) < 0.6)
    ccol = st.ceil[None, None, :] * (1 + 0.05 * (nz.fbm(cxw * 3, cyw * 3, 1)[..., None] - 0.5))
    cshade = 0.6 * (0.5 + 0.5 / (1 + 0.05 * planar_c**2))
    crgb = ccol * cshade[..., None]
    crgb = np.where(panel[..., None], np.array([1.0, 1.0, 0.97])[None, None, :] * 1.1, crgb)
    img[above] = crgb[above]
    lab[above] = 5
    depth[above] = zc_b[above]
    # rows exactly at cy outside wall region (no hit): leave black, label 0
    # ---- camera effects
    img = img * st.exposure
    yy, xx = np.mgrid[0:H, 0:W]
    rad = ((xx - cx) / (W / 2)) ** 2 + ((yy - cy) / (H / 2)) ** 2
    img = img * (1 - 0.18 * rad)[..., None]
    img = np.clip(img, 0, 1) ** (1 / 1.1)
    img = ndimage.gaussian_filter(img, sigma=(0.6 * W / 160, 0.6 * W / 160, 0))
    img = (
        img
        + rng.normal(0, 0.012, img.shape)
        + rng.normal(0, 1, img.shape) * 0.015 * np.sqrt(np.clip(img, 0, 1))
    )
    rgb = (np.clip(img, 0, 1) * 255 + 0.5).astype(np.uint8)
    dmm = np.where((depth >= 0.5) & (depth <= 4.5), np.round(depth * 1000), 0).astype(np.uint16)
    return rgb, lab, dmm


# ------------------------------------------------------------------------- main
def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("floorplan")
    ap.add_argument("out")
    ap.add_argument("--width", type=int, default=160)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--camera-height", type=float, default=1.0)
    a = ap.parse_args()
    rng = np.random.default_rng(a.seed)
    src = Path(a.floorplan)
    out = Path(a.out)
    m = Map(src)
    W = a.width
    H = W * 3 // 4
    fx = (W / 2) / np.tan(np.radians(29.0))
    cam = dict(
        width=W,
        height=H,
        fx=float(fx),
        fy=float(fx),
        cx=(W - 1) / 2.0,
        cy=float(H // 2),
        height_m=a.camera_height,
        depth_scale=1000,
        image_classes={4: "floor", 5: "ceiling"},
    )
    # path with clearance check
    for attempt in range(20):  # noqa: B007 (printed below)
        path, clear = plan_path(m, rng, a.frames)
        poses = drive(path, rng, a.frames)
        i, j = m.world_to_cell(poses[:, 0], poses[:, 1])
        row = m.H - 1 - j
        ok = (row >= 0).all() and (row < m.H).all() and (i >= 0).all() and (i < m.W).all()
        if ok and clear[row, i].min() > CLEAR_M and not m.occ[row, i].any():
            break
    else:
        raise RuntimeError("could not find a clear path")
    n_door = int(m.door[row, i].sum())
    print(
        f"path: min clearance {clear[row, i].min():.2f} m, frames in door cells {n_door}, "
        f"length {np.sum(np.hypot(*np.diff(poses[:, :2], axis=0).T)):.1f} m (attempt {attempt})"
    )
    out.mkdir(parents=True, exist_ok=True)
    for sub in ("rgb", "depth", "labels"):
        (out / sub).mkdir(exist_ok=True)
    shutil.copy(src / "map.yaml", out / "map.yaml")
    shutil.copy(src / m.meta["image"], out / m.meta["image"])
    shutil.copy(src / m.meta["labels"], out / m.meta["labels"])
    (out / "camera.yaml").write_text(yaml.safe_dump(cam, sort_keys=False))
    st = Style(rng)
    nz = Noise(rng)
    T = a.frames
    stamp = 1000.0 + 0.1 * np.arange(T)
    # odometry with noise: integrate noisy relative motion
    odom = np.zeros((T, 3))
    for t in range(1, T):
        x0, y0, t0 = poses[t - 1]
        x1, y1, t1 = poses[t]
        c, s = np.cos(t0), np.sin(t0)
        dxl = c * (x1 - x0) + s * (y1 - y0)
        dyl = -s * (x1 - x0) + c * (y1 - y0)
        dth = (t1 - t0 + np.pi) % (2 * np.pi) - np.pi
        dxl *= 1 + rng.normal(0, 0.03)
        dyl += rng.normal(0, 0.002)
        dth += rng.normal(0, 0.005) + 0.02 * abs(dxl) * rng.normal(0, 1)
        ox, oy, ot = odom[t - 1]
        odom[t] = (
            ox + np.cos(ot) * dxl - np.sin(ot) * dyl,
            oy + np.sin(ot) * dxl + np.cos(ot) * dyl,
            ot + dth,
        )
    u = np.arange(W)
    bearing = np.arctan2(cam["cx"] - u, cam["fx"]).astype(np.float32)
    labels = np.zeros((T, W), np.uint8)
    cyr = round(cam["cy"])
    for t in range(T):
        rgb, lab, dmm = render_frame(m, st, nz, cam, poses[t], rng)
        Image.fromarray(rgb, "RGB").save(out / "rgb" / f"{t:06d}.png")
        Image.fromarray(dmm).save(out / "depth" / f"{t:06d}.png")
        Image.fromarray(lab, "L").save(out / "labels" / f"{t:06d}.png")
        sl = lab[cyr].copy()
        sl[(sl == 4) | (sl == 5)] = 0
        labels[t] = sl
    np.savez(
        out / "sequence.npz",
        stamp=stamp.astype(np.float64),
        odom=odom.astype(np.float64),
        bearing=bearing,
        label=labels,
        range=np.full((T, W), np.nan, np.float32),
        range_max=np.float32(4.5),
    )
    with open(out / "groundtruth.tum", "w") as f:
        for t in range(T):
            x, y, th = poses[t]
            f.write(f"{stamp[t]:.6f} {x:.6f} {y:.6f} 0 0 0 {np.sin(th / 2):.9f} {np.cos(th / 2):.9f}\n")
    print("wrote", out)


if __name__ == "__main__":
    main()
