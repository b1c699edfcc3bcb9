"""Why a run on network labels fails: label confusion, flag precision and scan fit.

    python bench/label_diagnostics.py PERFECT_SEQ NET_SEQ [EST.tum ...]

PERFECT_SEQ and NET_SEQ are the same sequence with the simulator's scanlines and with
the network's (``sedar segment``), as in docs/RESULTS.md section 5. Prints (JSON lines):

* the confusion of NET's scanline labels against PERFECT's (rows: the simulator's label,
  0 = none, e.g. a surface beyond its 10 m label range; columns: the network's);
* when NET has ranges (``sedar segment --floor-range``): their error against the exact
  ray length from the ground-truth pose, on ``--range-samples`` random columns;
* for each estimate ``EST.tum`` (with ``EST.info.csv`` beside it, from ``sedar
  localise`` on either sequence): the share of frames flagged ``localised``, the share
  of those more than 1 m from the ground truth, and the *scan fit* (share of the
  labelled beams whose exact ray from a pose ends on a cell of the observed class,
  every 10th frame, the filter's 60 beams) at the estimate, split by right (< 1 m) and
  wrong, and at the ground truth.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path

import numpy as np

from sedar_jax.fields import build_fields
from sedar_jax.io.maps import load_map
from sedar_jax.io.sequence import load_sequence
from sedar_jax.io.tum import read_tum
from sedar_jax.pf.sensors import beam_indices

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from oracle import world_ray


def scan_fit(
    semantic_map, stop: np.ndarray, pose: np.ndarray, bearing: np.ndarray, label: np.ndarray
) -> float:
    """Share of labelled beams whose exact ray from ``pose`` (x, y, yaw) hits a cell of
    the observed class (NaN if no beam is labelled)."""
    agree = labelled = 0
    for b, lab in zip(bearing, label, strict=True):
        if lab == 0:
            continue
        labelled += 1
        ray = world_ray(semantic_map, stop, pose[0], pose[1], pose[2] + float(b), math.inf)
        agree += ray.kind == "hit" and int(semantic_map.labels[ray.row, ray.col]) == int(lab)
    return agree / labelled if labelled else math.nan


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("perfect")
    ap.add_argument("net")
    ap.add_argument("estimates", nargs="*")
    ap.add_argument("--every", type=int, default=10)
    ap.add_argument("--beams", type=int, default=60)
    ap.add_argument("--range-samples", type=int, default=600)
    args = ap.parse_args(argv)
    perfect, net = load_sequence(args.perfect), load_sequence(args.net)
    truth, seen = perfect.label.ravel().astype(np.int64), net.label.ravel().astype(np.int64)
    size = int(max(truth.max(), seen.max())) + 1
    counts = np.bincount(truth * size + seen, minlength=size * size).reshape(size, size)
    names = {0: "none", **perfect.map.classes}
    print(
        json.dumps(
            {
                "confusion_rows_perfect_cols_net": {
                    names.get(i, str(i)): counts[i].tolist() for i in range(size)
                },
                "classes": [names.get(i, str(i)) for i in range(size)],
            }
        )
    )
    semantic_map = load_map(Path(args.perfect) / "map.yaml")
    fields, _ = build_fields(semantic_map)
    stop = np.asarray(fields.ray_dist) < 0
    beams = beam_indices(perfect.label.shape[1], args.beams)
    if np.isfinite(net.range).any():
        frames_with, columns_with = np.nonzero(np.isfinite(net.range))
        count = min(args.range_samples, len(frames_with))
        pick = np.random.default_rng(0).choice(len(frames_with), count, replace=False)
        relative = []
        for t, k in zip(frames_with[pick], columns_with[pick], strict=True):
            x, y, yaw = net.groundtruth[t]
            ray = world_ray(semantic_map, stop, x, y, yaw + float(net.bearing[k]), math.inf)
            # distance 0: the true pose stands in a map cell that stops rays (a door of the
            # world that the map has somewhere else); no range to compare with
            if ray.kind == "hit" and ray.distance > 0:
                true_m = ray.distance * semantic_map.resolution
                relative.append(abs(float(net.range[t, k]) - true_m) / true_m)
        print(json.dumps({"ranges_finite_share": round(float(np.isfinite(net.range).mean()), 3),
                          "range_relative_error_median": round(float(np.median(relative)), 3),
                          "range_relative_error_90": round(float(np.quantile(relative, 0.9)), 3),
                          "samples": len(relative)}))  # fmt: skip
    for est_path in args.estimates:
        _, est = read_tum(est_path)  # f64[T, 3] x, y, yaw
        seq = net if Path(est_path).resolve().is_relative_to(Path(args.net).resolve()) else perfect
        gt = seq.groundtruth
        with open(Path(est_path).with_suffix(".info.csv")) as handle:
            localised = np.array([int(r["localised"]) for r in csv.DictReader(handle)], bool)
        error = np.hypot(est[:, 0] - gt[:, 0], est[:, 1] - gt[:, 1])
        wrong = error > 1.0
        frames = range(0, len(error), args.every)
        fit_est = np.array(
            [scan_fit(semantic_map, stop, est[t], seq.bearing[beams], seq.label[t, beams]) for t in frames]
        )
        fit_gt = np.array(
            [scan_fit(semantic_map, stop, gt[t], seq.bearing[beams], seq.label[t, beams]) for t in frames]
        )
        sampled_wrong = wrong[list(frames)]
        print(
            json.dumps(
                {
                    "estimate": est_path,
                    "localised": round(float(localised.mean()), 3),
                    "wrong_when_localised": round(float(wrong[localised].mean()), 3)
                    if localised.any()
                    else None,
                    "wrong": round(float(wrong.mean()), 3),
                    "fit_at_estimate_right": round(float(np.nanmedian(fit_est[~sampled_wrong])), 3)
                    if (~sampled_wrong).any()
                    else None,
                    "fit_at_estimate_wrong": round(float(np.nanmedian(fit_est[sampled_wrong])), 3)
                    if sampled_wrong.any()
                    else None,
                    "fit_at_groundtruth": round(float(np.nanmedian(fit_gt)), 3),
                }
            )
        )


if __name__ == "__main__":
    main()
