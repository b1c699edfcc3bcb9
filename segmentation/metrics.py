"""Segmentation scores: confusion matrix, per-class IoU, scanline accuracy."""

from __future__ import annotations

import numpy as np

from segmentation.camera import Camera
from segmentation.render import CEILING, CLASS_NAMES, DOOR, FLOOR, NUM_CLASSES, WALL, WINDOW
from segmentation.scanline import extract_scanline, label_confidence

SEMANTIC = (WALL, DOOR, WINDOW)


def confusion(truth: np.ndarray, pred: np.ndarray, num_classes: int = NUM_CLASSES) -> np.ndarray:
    """i64[C, C]: counts of (true class, predicted class) over all pixels."""
    t = np.asarray(truth, np.int64).ravel()
    p = np.asarray(pred, np.int64).ravel()
    return np.bincount(t * num_classes + p, minlength=num_classes**2).reshape(num_classes, num_classes)


def iou(conf: np.ndarray) -> np.ndarray:
    """f64[C]: intersection over union per class (NaN for a class absent from truth and prediction)."""
    tp = np.diag(conf).astype(np.float64)
    denom = conf.sum(0) + conf.sum(1) - tp
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(denom > 0, tp / denom, np.nan)


def scanline_accuracy(truth: np.ndarray, pred: np.ndarray, camera: Camera) -> tuple[float, np.ndarray]:
    """Fraction of columns whose scanline label (band vote) matches, over frames u8[N, H, W].

    Returns:
        (accuracy, i64[C, C] confusion of the scanline labels).
    """
    conf = np.zeros((NUM_CLASSES, NUM_CLASSES), np.int64)
    for t, p in zip(truth, pred, strict=True):
        lt, _, _ = extract_scanline(t, camera, ignore=(FLOOR, CEILING))
        lp, _, _ = extract_scanline(p, camera, ignore=(FLOOR, CEILING))
        conf += confusion(lt, lp)
    return float(np.trace(conf) / max(conf.sum(), 1)), conf


def selective_scanline_accuracy(
    truth: np.ndarray,
    pred: np.ndarray,
    band_probs: np.ndarray,
    camera: Camera,
    thresholds: tuple[float, ...],
) -> list[dict[str, float]]:
    """What dropping unsure scanline labels (``sedar segment --min-confidence``) keeps.

    Over the columns the network labels wall, door or window: for each threshold, the
    share of them whose :func:`~segmentation.scanline.label_confidence` reaches it
    (``kept``) and the share of those whose label is the true one (``precision``).

    Args:
        truth, pred: u8[N, H, W] true and predicted class images.
        band_probs: f[N, C, B, W] the network's class probabilities on the band rows.
        camera: intrinsics (the band is :func:`~segmentation.scanline.band_rows`'s).
        thresholds: confidence thresholds, 0-1.
    """
    labels, truths, confidences = [], [], []
    for t, p, probs in zip(truth, pred, band_probs, strict=True):
        lt, _, _ = extract_scanline(t, camera, ignore=(FLOOR, CEILING))
        lp, _, _ = extract_scanline(p, camera, ignore=(FLOOR, CEILING))
        labels.append(lp)
        truths.append(lt)
        confidences.append(label_confidence(probs, lp, (FLOOR, CEILING)))
    lp, lt, c = (np.concatenate(a) for a in (labels, truths, confidences))
    semantic = np.isin(lp, SEMANTIC)
    rows = []
    for th in thresholds:
        kept = semantic & (c >= th)
        rows.append(
            {
                "min_confidence": round(float(th), 4),
                "kept": round(float(kept.sum() / max(semantic.sum(), 1)), 4),
                "precision": round(float(np.mean(lp[kept] == lt[kept])) if kept.any() else float("nan"), 4),
            }
        )
    return rows


def label_confusion(conf: np.ndarray) -> dict[str, dict[str, float]]:
    """P(observed | true) over wall/door/window from a scanline confusion (i64[C, C],
    rows true, columns predicted), keyed by class name: the filter's
    ``label_confusion`` setting. A true class's columns predicted as anything else
    (other, floor, ceiling) become label 0 in a scan and carry no term, so each row
    sums to at most 1. A class with no true column is left out (observed as itself).
    """
    rows = {}
    for t in SEMANTIC:
        total = conf[t].sum()
        if total > 0:
            rows[CLASS_NAMES[t]] = {CLASS_NAMES[o]: round(float(conf[t, o] / total), 4) for o in SEMANTIC}
    return rows
