"""The segmentation network on frames of other renderers (the cross-renderer check).

    python bench/cross_renderer.py [--weights W ...] [--work DIR] [--frames N]

Writes eight RGB sequences with two renderers written from
``shared/spec/dataset-format.md`` alone by two outside testers in session 18, neither
importing project code:

* ``a``: ``bench/independent_frames.py`` (Lambertian light, plain walls with skirting,
  wooden doors with handles, windows onto a sky, tiled floors, ceiling lights), four
  floorplans, 300 frames each;
* ``b``: ``bench/independent_frames_b.py``, written without sight of ``a`` or of the
  project's renderers (plaster, wallpaper, wainscot; panel, flush and wooden doors;
  curtains and blinds; carpet and wooden floors; lamps, ambient occlusion, JPEG), four
  floorplans, 200 frames each;

all at 160 x 120 on the shared floorplans, then scores every ``--weights`` file on about
``--frames`` frames of each sequence (``python -m segmentation.score_sequences``,
labelled as ``sedar segment`` labels) and prints one JSON line per weights file and
renderer: pooled mean IoU over wall/door/window, per-class IoU, scanline accuracy, and
per sequence [mIoU, scanline accuracy]. The sequences are kept in ``--work`` (default:
a temporary directory, removed at the end).

The look-variety training option of session 18 (``segmentation.train --look-variety``)
was designed after a look at renderer ``a``'s frames; ``b`` was written and scored
before anyone had seen a frame of it, and is the unseen one.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

from segmentation.data import floorplan_root

BENCH = Path(__file__).resolve().parent
REPO = BENCH.parent

#: renderer -> (generator script, frames, ((floorplan, sequence name, generator seed), ...))
RENDERERS = {
    "a": (
        "independent_frames.py",
        300,
        (
            ("cubicasa5k_phb_1_floor2", "cubi", 0),
            ("zind_sample_000", "zind", 1),
            ("r2v_284d0d4b_0001", "r2v", 2),
            ("cubicasa5k_colorful_9769", "colorful", 3),
        ),
    ),
    "b": (
        "independent_frames_b.py",
        200,
        (
            ("cubicasa5k_colorful_9769", "colorful", 11),
            ("cubicasa5k_fra_model", "fra_model", 12),
            ("cubicasa5k_phb_333", "phb_333", 13),
            ("cubicasa5k_phb_1_floor2", "phb_1_floor2", 14),
        ),
    ),
}


def score(seqs: list[str], weights: str | None, frames: int, work: Path, renderer: str) -> dict:
    """One weights file's scores on one renderer's sequences (score_sequences, pooled)."""
    result_path = work / "scores.json"
    cmd = [sys.executable, "-m", "segmentation.score_sequences", *seqs, "--frames", str(frames)]
    if weights:
        cmd += ["--weights", weights]
    subprocess.run([*cmd, "--json", str(result_path)], check=True, capture_output=True, cwd=REPO)
    result = json.loads(result_path.read_text())
    return {
        "renderer": renderer,
        "weights": weights or "shipped",
        "miou_wall_door_window": result["all"]["miou_wall_door_window"],
        "scanline_accuracy": result["all"]["scanline_accuracy"],
        "iou": result["all"]["iou"],
        "per_sequence": {
            Path(k).name: [v["miou_wall_door_window"], v["scanline_accuracy"]]
            for k, v in result["sequences"].items()
        },
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--weights", nargs="+", default=[None], help="state_dicts (default: the shipped weights)")
    ap.add_argument("--work", type=Path, default=None, help="keep the sequences here")
    ap.add_argument("--frames", type=int, default=200, help="frames scored per sequence (about)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = args.work or Path(tmp)
        for renderer, (script, frames, sequences) in RENDERERS.items():
            seqs = []
            for plan, name, seed in sequences:
                out = work / renderer / name
                if not (out / "sequence.npz").exists():
                    generator = [sys.executable, str(BENCH / script), str(floorplan_root() / plan), str(out)]
                    options = ["--frames", str(frames), "--seed", str(seed)]
                    subprocess.run([*generator, *options], check=True, capture_output=True)
                seqs.append(str(out))
            for weights in args.weights:
                print(json.dumps(score(seqs, weights, args.frames, work, renderer)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
