"""The segmentation network on frames of another renderer (the cross-renderer check).

    python bench/cross_renderer.py [--weights W ...] [--work DIR] [--frames N]

Writes four RGB sequences with ``bench/independent_frames.py`` (a renderer written from
``shared/spec/dataset-format.md`` alone, by an outside tester in session 18: Lambertian
light, plain walls with skirting, wooden doors with handles, windows onto a sky, tiled
floors, ceiling lights; no project code) on four of the shared floorplans, 300 frames
each at 160 x 120, then scores every ``--weights`` file on about ``--frames`` frames of
each (``python -m segmentation.score_sequences``, labelled as ``sedar segment`` labels)
and prints one JSON line per weights file: pooled and per-sequence mean IoU over
wall/door/window, per-class IoU and scanline accuracy. The sequences are kept in
``--work`` (default: a temporary directory, removed at the end).

The look-variety training option of session 18 was designed after a look at this
renderer's frames, so it is no longer an unseen renderer for weights trained with it.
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

#: (floorplan, sequence name, generator seed)
SEQUENCES = (
    ("cubicasa5k_phb_1_floor2", "cubi", 0),
    ("zind_sample_000", "zind", 1),
    ("r2v_284d0d4b_0001", "r2v", 2),
    ("cubicasa5k_colorful_9769", "colorful", 3),
)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--weights", nargs="+", default=[None], help="state_dicts (default: the shipped weights)")
    ap.add_argument("--work", type=Path, default=None, help="keep the sequences here")
    ap.add_argument("--frames", type=int, default=100, help="frames scored per sequence")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = args.work or Path(tmp)
        seqs = []
        for plan, name, seed in SEQUENCES:
            out = work / name
            if not (out / "sequence.npz").exists():
                generator = [sys.executable, str(BENCH / "independent_frames.py")]
                where = [str(floorplan_root() / plan), str(out), "--frames", "300", "--seed", str(seed)]
                subprocess.run([*generator, *where], check=True, capture_output=True)
            seqs.append(str(out))
        for weights in args.weights:
            result_path = work / "scores.json"
            cmd = [sys.executable, "-m", "segmentation.score_sequences", *seqs, "--frames", str(args.frames)]
            if weights:
                cmd += ["--weights", weights]
            subprocess.run([*cmd, "--json", str(result_path)], check=True, capture_output=True, cwd=REPO)
            result = json.loads(result_path.read_text())
            row = {
                "weights": weights or "shipped",
                "miou_wall_door_window": result["all"]["miou_wall_door_window"],
                "scanline_accuracy": result["all"]["scanline_accuracy"],
                "iou": result["all"]["iou"],
                "per_sequence": {
                    Path(k).name: [v["miou_wall_door_window"], v["scanline_accuracy"]]
                    for k, v in result["sequences"].items()
                },
            }
            print(json.dumps(row), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
