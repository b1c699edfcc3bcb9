"""Figures of a run: floorplan, paths, error curves (the paper's Figs. 6-9) and particle clouds.

Matplotlib is imported inside the functions and only its object API is used (``Figure``
with the Agg canvas, never ``pyplot``), so importing this module is cheap, no display is
needed and no global figure registry is left holding memory. Every ``plot_*`` function
writes its PNG atomically (temporary file beside the target, then rename).

Maps are drawn in world coordinates, metres, following map_server: row 0 of the image is
the top of the map (largest y) and ``origin`` is the lower-left corner of the lower-left
pixel; a non-zero origin yaw rotates the image about that corner.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from sedar_jax.io.atomic import atomic_open
from sedar_jax.io.maps import FREE, OCCUPIED, SemanticMap

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure
    from matplotlib.image import AxesImage

FREE_RGB = (1.0, 1.0, 1.0)
OCCUPIED_RGB = (0.25, 0.25, 0.25)
UNKNOWN_RGB = (0.82, 0.82, 0.82)
CLASS_RGB = {
    "wall": (0.12, 0.23, 0.54),
    "door": (0.90, 0.45, 0.05),
    "window": (0.15, 0.75, 0.90),
}
"""Fixed colours of the classes the filter knows; any other class takes a tab10 colour."""

DPI = 120
LOG_FLOOR_M = 1e-3
"""Smallest error drawn on a log axis, metres (1 mm: below any error that matters here)."""


def class_colours(semantic_map: SemanticMap) -> dict[int, tuple[float, float, float]]:
    """RGB in [0, 1] for each class id named in the map or present in its labels."""
    from matplotlib import colormaps

    ids = sorted(set(semantic_map.classes) | (set(np.unique(semantic_map.labels).tolist()) - {0}))
    cmap = colormaps["tab10"]
    colours: dict[int, tuple[float, float, float]] = {}
    other = 0
    for cid in ids:
        name = semantic_map.classes.get(cid, "")
        if name in CLASS_RGB:
            colours[cid] = CLASS_RGB[name]
        else:
            # tab10's 0, 1 and 9 are close to the fixed wall, door and window colours
            slot = (2, 3, 4, 5, 6, 7, 8)[other % 7]
            colours[cid] = tuple(float(c) for c in cmap(slot)[:3])
            other += 1
    return colours


def floorplan_rgb(semantic_map: SemanticMap) -> np.ndarray:
    """f32[H, W, 3] picture of the map in image order (row 0 = top).

    Labelled cells take their class colour whatever their occupancy (a door is free);
    the rest are white (free), dark grey (occupied) or light grey (unknown, anything
    between free and occupied).
    """
    occupancy = semantic_map.occupancy
    rgb = np.empty((*occupancy.shape, 3), np.float32)
    rgb[:] = UNKNOWN_RGB
    rgb[occupancy == FREE] = FREE_RGB
    rgb[occupancy == OCCUPIED] = OCCUPIED_RGB
    for cid, colour in class_colours(semantic_map).items():
        rgb[semantic_map.labels == cid] = colour
    return rgb


def map_bounds(semantic_map: SemanticMap) -> tuple[float, float, float, float]:
    """(xmin, xmax, ymin, ymax) of the map's corners in world coordinates, metres."""
    width, height = semantic_map.size_m
    ox, oy, yaw = semantic_map.origin
    c, s = math.cos(yaw), math.sin(yaw)
    corners = np.array([[0.0, 0.0], [width, 0.0], [0.0, height], [width, height]])
    xs = ox + c * corners[:, 0] - s * corners[:, 1]
    ys = oy + s * corners[:, 0] + c * corners[:, 1]
    return float(xs.min()), float(xs.max()), float(ys.min()), float(ys.max())


def draw_floorplan(ax: Axes, semantic_map: SemanticMap, *, legend: bool = True) -> AxesImage:
    """Draw the semantic floorplan on ``ax`` in world coordinates (metres).

    Args:
        ax: matplotlib axes.
        semantic_map: the map; its arrays are in image order (row 0 = largest y).
        legend: add a legend of free / occupied / unknown and each class present.

    Returns:
        The ``AxesImage``: its data is :func:`floorplan_rgb` (image order), drawn with
        ``origin="upper"`` and ``extent`` = (x0, x0 + W res, y0, y0 + H res) in the map
        frame (x0, y0 = the origin), rotated about the origin by its yaw if non-zero.
    """
    from matplotlib.patches import Patch
    from matplotlib.transforms import Affine2D

    ox, oy, yaw = semantic_map.origin
    width, height = semantic_map.size_m
    image = ax.imshow(
        floorplan_rgb(semantic_map),
        origin="upper",
        extent=(ox, ox + width, oy, oy + height),
        interpolation="nearest",
        zorder=0,
    )
    if yaw != 0.0:
        image.set_transform(Affine2D().rotate_around(ox, oy, yaw) + ax.transData)
    xmin, xmax, ymin, ymax = map_bounds(semantic_map)
    ax.set_xlim(xmin, xmax)
    ax.set_ylim(ymin, ymax)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if legend:
        handles = [
            Patch(facecolor=FREE_RGB, edgecolor="0.5", label="free"),
            Patch(facecolor=OCCUPIED_RGB, label="occupied"),
            Patch(facecolor=UNKNOWN_RGB, label="unknown"),
        ]
        present = set(np.unique(semantic_map.labels).tolist())
        for cid, colour in class_colours(semantic_map).items():
            if cid in present:
                handles.append(Patch(facecolor=colour, label=semantic_map.classes.get(cid, f"class {cid}")))
        ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
    return image


def _new_figure(width_in: float, height_in: float) -> Figure:
    from matplotlib.figure import Figure

    return Figure(figsize=(width_in, height_in), dpi=DPI, layout="constrained")


def _save(fig: Figure, path_png: str | Path) -> None:
    try:
        with atomic_open(path_png, "wb") as handle:
            fig.savefig(handle, format="png", dpi=DPI)
    finally:
        fig.clear()


def _map_figure_size(semantic_map: SemanticMap, panels: int = 1) -> tuple[float, float]:
    xmin, xmax, ymin, ymax = map_bounds(semantic_map)
    aspect = (ymax - ymin) / max(xmax - xmin, 1e-9)
    width = 6.0
    return width * panels + 2.0, float(np.clip(width * aspect, 3.0, 12.0)) + 0.8


def _poses(name: str, poses: np.ndarray) -> np.ndarray:
    array = np.asarray(poses, np.float64)
    if array.ndim != 2 or array.shape[1] != 3:
        raise ValueError(f"{name}: need poses of shape (T, 3), got {array.shape}")
    return array


def plot_paths(
    path_png: str | Path,
    semantic_map: SemanticMap,
    gt_poses: np.ndarray,
    estimates: Mapping[str, np.ndarray],
    convergence: Mapping[str, int | None],
    title: str,
) -> None:
    """Floorplan with the true path and each approach's estimated path (Fig. 7 of the paper).

    Args:
        path_png: output file (PNG, written atomically).
        semantic_map: the floorplan.
        gt_poses: f64[T, 3] x, y (m), yaw (rad), map frame.
        estimates: approach name -> f64[Te, 3] estimated poses, map frame.
        convergence: approach name -> index into that approach's poses where it
            converged (``metrics.evaluate``'s ``convergence_frame``), or None; a missing
            name means None. A star marks the point.
        title: figure title.
    """
    from matplotlib import colormaps

    gt = _poses("ground truth", gt_poses)
    fig = _new_figure(*_map_figure_size(semantic_map))
    ax = fig.add_subplot()
    draw_floorplan(ax, semantic_map, legend=False)
    ax.plot(gt[:, 0], gt[:, 1], color="black", lw=2.0, label="ground truth", zorder=2)
    ax.plot(gt[0, 0], gt[0, 1], "o", color="black", ms=6, zorder=3)
    cmap = colormaps["tab10"]
    for number, (name, poses) in enumerate(estimates.items()):
        est = _poses(name, poses)
        colour = cmap((number + 3) % 10)  # skip tab10's first colours, close to the class colours
        ax.plot(est[:, 0], est[:, 1], color=colour, lw=1.2, label=name, zorder=4)
        frame = convergence.get(name)
        if frame is not None:
            if not 0 <= frame < len(est):
                raise ValueError(f"{name}: convergence frame {frame} outside its {len(est)} poses")
            ax.plot(
                est[frame, 0],
                est[frame, 1],
                "*",
                ms=14,
                color=colour,
                markeredgecolor="black",
                label=f"{name} converged (frame {frame})",
                zorder=5,
            )
    ax.set_title(title)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize="small")
    _save(fig, path_png)


def plot_errors(
    path_png: str | Path, errors: Mapping[str, np.ndarray], title: str, *, log_scale: bool = True
) -> None:
    """Translation error versus frame for each approach (the paper's error plots).

    Args:
        path_png: output file (PNG, written atomically).
        errors: approach name -> f64[T] error per frame, metres (NaN leaves a gap), e.g.
            ``metrics.per_frame_errors``.
        title: figure title.
        log_scale: logarithmic y axis (errors span metres to centimetres); errors are
            then floored at ``LOG_FLOOR_M`` so an exact zero stays on the plot.
    """
    fig = _new_figure(8.0, 4.5)
    ax = fig.add_subplot()
    for name, values in errors.items():
        e = np.asarray(values, np.float64)
        if e.ndim != 1:
            raise ValueError(f"{name}: need a 1-D error array, got shape {e.shape}")
        ax.plot(np.arange(len(e)), np.maximum(e, LOG_FLOOR_M) if log_scale else e, lw=1.3, label=name)
    for level, style in ((1.0, "--"), (0.5, ":")):
        ax.axhline(level, color="0.4", ls=style, lw=0.8, zorder=0)
    if log_scale:
        ax.set_yscale("log")
    ax.set_xlabel("frame")
    ax.set_ylabel("translation error (m)")
    ax.set_title(title)
    ax.grid(True, which="major", alpha=0.3)
    if errors:
        ax.legend(fontsize="small")
    _save(fig, path_png)


def plot_clouds(
    path_png: str | Path,
    semantic_map: SemanticMap,
    clouds: Sequence[tuple[str, np.ndarray, np.ndarray]],
    gt_poses_at: Sequence[np.ndarray],
) -> None:
    """Particle clouds side by side (e.g. start, mid-convergence, converged), as Fig. 6.

    Args:
        path_png: output file (PNG, written atomically).
        semantic_map: the floorplan.
        clouds: (panel title, f32[N, 3] particles x, y (m), yaw (rad), f32[N] weights
            >= 0, any scale) per panel. Heavier particles are drawn darker and on top.
        gt_poses_at: f64[3] true pose for each panel; a red cross with a 1 m heading
            arrow marks it.
    """
    if len(clouds) != len(gt_poses_at):
        raise ValueError(f"{len(clouds)} clouds but {len(gt_poses_at)} true poses")
    if not clouds:
        raise ValueError("need at least one cloud")
    fig = _new_figure(*_map_figure_size(semantic_map, panels=len(clouds)))
    axes = fig.subplots(1, len(clouds), squeeze=False)[0]
    scatter = None
    for number, (ax, (title, particles, weights), truth) in enumerate(
        zip(axes, clouds, gt_poses_at, strict=True)
    ):
        draw_floorplan(ax, semantic_map, legend=number == len(clouds) - 1)
        p = np.asarray(particles, np.float64)
        w = np.asarray(weights, np.float64)
        if p.ndim != 2 or p.shape[1] != 3 or w.shape != (p.shape[0],):
            raise ValueError(f"{title}: need particles (N, 3) and weights (N,), got {p.shape}, {w.shape}")
        w = np.where(np.isfinite(w) & (w > 0), w, 0.0)
        relative = w / w.max() if w.max() > 0 else np.ones_like(w)
        order = np.argsort(relative, kind="stable")
        scatter = ax.scatter(
            p[order, 0],
            p[order, 1],
            c=relative[order],
            s=3,
            cmap="viridis_r",
            vmin=0.0,
            vmax=1.0,
            linewidths=0,
            zorder=3,
        )
        x, y, yaw = (float(v) for v in np.asarray(truth, np.float64)[:3])
        ax.plot(x, y, "x", color="red", ms=10, mew=2.5, zorder=5)
        ax.annotate(
            "",
            xy=(x + math.cos(yaw), y + math.sin(yaw)),
            xytext=(x, y),
            arrowprops={"arrowstyle": "->", "color": "red", "lw": 1.5},
            zorder=5,
        )
        ax.set_title(f"{title} ({len(p)} particles)")
    if scatter is not None:
        fig.colorbar(scatter, ax=list(axes), label="weight / max weight", shrink=0.8, location="bottom")
    _save(fig, path_png)
