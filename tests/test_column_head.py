"""The per-column head probe (bench/column_head.py) learns and reads the network's columns."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))

from column_head import PROFILE_BINS, VOTING_CLASSES, column_features, head_labels, train_head

from segmentation.weights_io import load_model


def test_head_learns_a_per_column_rule() -> None:
    """Labels that are the largest of the first four inputs of each column: the head must
    find them on frames it did not train on (a chance labeller scores 0.25)."""
    rng = np.random.default_rng(0)
    feats = rng.normal(size=(384, 8, 32)).astype(np.float16)
    truth = feats[:, :VOTING_CLASSES].argmax(1).astype(np.uint8)
    head = train_head(feats[:320], truth[:320], epochs=40, hidden=32)
    accuracy = float((head_labels(head, feats[320:]) == truth[320:]).mean())
    assert accuracy > 0.85


def test_column_features_shape_and_probability_profile() -> None:
    model = load_model(None)
    rgb = np.random.default_rng(1).integers(0, 256, (2, 120, 160, 3), dtype=np.uint8)
    feats = column_features(model, rgb)
    channels = model.config.base
    assert feats.shape == (2, model.config.num_classes * PROFILE_BINS + 3 * channels, 160)
    profile = feats[:, : model.config.num_classes * PROFILE_BINS].astype(np.float64)
    per_bin = profile.reshape(2, model.config.num_classes, PROFILE_BINS, 160).sum(1)
    np.testing.assert_allclose(per_bin, 1.0, atol=5e-3)  # class probabilities, f16
