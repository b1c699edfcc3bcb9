"""From a per-pixel label image to a SeDAR scanline (label, bearing, range per column).

The paper reads the semantic label of each column at the horizon: the camera's optical
axis is horizontal, so the row at ``cy`` sees the map's walls, doors and windows at the
sensor's height. A single row is brittle (a one-pixel slip of the segmentation flips a
column), so the label is a vote over a band of rows around ``cy`` in which floor and
ceiling do not vote. Bearings follow the dataset spec, atan2(cx - u, fx); the range is the
z-depth over cos(bearing).

Without depth, a range can still come from the image (:func:`floor_line_range`): the
floor is a plane ``height_m`` below a horizontal optical axis, so the row where a column's
floor ends fixes the distance to the surface standing on it.
"""

from __future__ import annotations

import numpy as np

from segmentation.camera import Camera

DEFAULT_BAND = 7


def band_rows(camera: Camera, band: int = DEFAULT_BAND) -> np.ndarray:
    """i64[B]: the image rows within ``band / 2`` of ``cy`` (at least the row nearest cy).

    Args:
        camera: intrinsics; ``cy`` in pixels.
        band: band height, pixels.
    """
    half = max(band, 1) / 2.0
    rows = np.arange(camera.height)
    sel = rows[np.abs(rows - camera.cy) <= half]
    if sel.size == 0:
        sel = np.array([int(np.clip(round(camera.cy), 0, camera.height - 1))])
    return sel


def vote_labels(band_labels: np.ndarray, ignore: tuple[int, ...], centre_weight: np.ndarray) -> np.ndarray:
    """u8[W]: per column, the most frequent label of ``band_labels`` (u8[B, W]) not in ``ignore``.

    Ties go to the label nearer the centre row (``centre_weight``, f[B], small positive
    tie-breakers). A column with no voting row gets 0.
    """
    B, W = band_labels.shape
    votes = np.zeros((256, W), np.float64)
    weight = 1.0 + centre_weight[:, None] * np.ones((1, W))
    voting = ~np.isin(band_labels, np.asarray(ignore, np.uint8))
    cols = np.broadcast_to(np.arange(W)[None, :], (B, W))
    np.add.at(votes, (band_labels[voting].astype(np.int64), cols[voting]), weight[voting])
    best = np.argmax(votes, axis=0).astype(np.uint8)
    return np.where(votes.max(axis=0) > 0, best, 0).astype(np.uint8)


def label_confidence(band_probs: np.ndarray, label: np.ndarray, ignore: tuple[int, ...]) -> np.ndarray:
    """f32[W]: how sure the network is of each column's scanline label.

    The share of the voted label in the band's probability mass over the classes that
    vote (not in ``ignore``): mean over the band rows of P(label), over the mean of the
    voting classes' P. 1 for a column whose label is 0 or whose band holds no voting mass.

    Args:
        band_probs: f[C, B, W] class probabilities of the band rows (C network classes).
        label: u8[W] the voted label of each column (:func:`vote_labels`).
        ignore: class ids that do not vote (floor, ceiling).
    """
    probs = np.asarray(band_probs, np.float64).mean(axis=1)  # [C, W]
    voting = np.ones(probs.shape[0], bool)
    voting[[c for c in ignore if c < probs.shape[0]]] = False
    mass = probs[voting].sum(axis=0)
    label = np.asarray(label, np.int64)
    mine = probs[np.clip(label, 0, probs.shape[0] - 1), np.arange(label.size)]
    share = np.divide(mine, mass, out=np.ones_like(mass), where=mass > 0)
    return np.where(label == 0, 1.0, share).astype(np.float32)


def extract_scanline(
    label_image: np.ndarray,
    camera: Camera,
    depth: np.ndarray | None = None,
    band: int = DEFAULT_BAND,
    ignore: tuple[int, ...] = (4, 5),
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The scanline at the horizon row of one frame.

    Args:
        label_image: u8[H, W] class ids per pixel.
        camera: intrinsics of the image (``cy`` is the horizon row).
        depth: optional f[H, W] z-depth in metres, 0 or NaN = invalid.
        band: rows around ``cy`` that vote, pixels.
        ignore: ids that do not vote (floor and ceiling; pass the sequence's ids). Id 0
            (other / furniture) votes; a column whose band is all ignored ids gets 0.

    Returns:
        (label u8[W], bearing f32[W] radians positive to the left, range f32[W] metres,
        planar, NaN where no valid depth in the band or no depth image).
    """
    label_image = np.asarray(label_image)
    if label_image.shape != (camera.height, camera.width):
        raise ValueError(f"label image is {label_image.shape}, camera is {(camera.height, camera.width)}")
    rows = band_rows(camera, band)
    centre_weight = 1e-3 / (1.0 + np.abs(rows - camera.cy))
    label = vote_labels(label_image[rows].astype(np.uint8), ignore, centre_weight)
    bearing = camera.bearings()
    rng = np.full(camera.width, np.nan, np.float32)
    if depth is not None:
        depth = np.asarray(depth, np.float64)
        if depth.shape != label_image.shape:
            raise ValueError(f"depth image is {depth.shape}, labels are {label_image.shape}")
        d = depth[rows]
        d = np.where(np.isfinite(d) & (d > 0), d, np.nan)
        any_valid = np.isfinite(d).any(axis=0)
        z = np.full(camera.width, np.nan)
        if any_valid.any():
            z[any_valid] = np.nanmedian(d[:, any_valid], axis=0)
        rng = (z / np.cos(bearing.astype(np.float64))).astype(np.float32)
    return label, bearing.astype(np.float32), rng


def floor_line_range(label_image: np.ndarray, camera: Camera, floor_id: int = 4) -> np.ndarray:
    """f32[W] planar range (m) per column from where the floor ends (ground-plane constraint).

    A column's floor is the run of ``floor_id`` pixels up from the bottom row; the
    surface it meets stands at the boundary above the run's top pixel, ``v = top - 0.5``
    in pixel-centre coordinates. With the optical axis horizontal at ``camera.height_m``
    above the floor, that boundary is at depth ``z = height_m * fy / (v - cy)``, and the
    planar range is ``z / cos(bearing)``. The error grows with distance: one pixel of
    boundary is ``z / (v - cy)`` of depth (at 160 x 120, 7 % at 10 m).

    NaN where the bottom row is not floor (furniture in front, a look at a wall from
    close up) or the floor reaches the horizon.

    Args:
        label_image: u8[H, W] class ids per pixel.
        camera: intrinsics and mounting height.
        floor_id: the floor's id in ``label_image``.
    """
    label_image = np.asarray(label_image)
    if label_image.shape != (camera.height, camera.width):
        raise ValueError(f"label image is {label_image.shape}, camera is {(camera.height, camera.width)}")
    floor_from_bottom = np.cumprod(label_image[::-1] == floor_id, axis=0).sum(axis=0)  # i64[W] rows
    below_horizon = (camera.height - floor_from_bottom - 0.5) - camera.cy  # pixels
    valid = (floor_from_bottom > 0) & (below_horizon > 0)
    depth = camera.height_m * camera.fy / np.where(valid, below_horizon, 1.0)
    planar = depth / np.cos(camera.bearings().astype(np.float64))
    return np.where(valid, planar, np.nan).astype(np.float32)
