"""RGB-only end-to-end runs of segmentation weights: the runs every ship rule since stage 12 used.

    python bench/rgb_runs.py [--weights perfect shipped W.pt ...] [--min-confidence 0.6 ...]
                             [--sets office b] [--office-seeds 0 1 2 3] [--office-filter-seeds 0 ... 5]
                             [--b-filter-seeds 0 ... 8] [--work DIR] [--office-frames 450] [--b-frames 200]

Two sets of RGB sequences, no depth:

* ``office``: the built-in office, ``sedar simulate --frames N --columns 160 --no-range
  --rgb --seed S`` for each office seed; runs use ``sedar_jax/configs/demo.yaml``;
* ``b``: renderer ``b`` (``bench/independent_frames_b.py``, an outside tester's renderer
  written from the spec alone, the sequences of ``bench/cross_renderer.py``) on four
  shared floorplans; runs use the default settings.

For each ``--weights`` entry (``perfect``: the ground-truth labels, ``shipped``: the
shipped network, else a state_dict file) each sequence is copied and labelled (``sedar
segment [--weights W] --min-confidence M``; ``perfect`` keeps the simulator's labels in
the office and runs ``sedar segment --from-labels`` on ``b``), then localised from a
room-level start with every filter seed of its set (``sedar localise SEQ --mode rays
--init room --seed F``; by default 0-5 in the office and 0-8 on ``b``, as in the rules)
and scored (``sedar evaluate GT EST --json``). Prints one JSON line per run (aligned ATE
RMSE m, ``success_1m``: the run ends within 1 m) and one summary line per
weights entry and set: runs within 1 m, the mean aligned ATE, and per sequence the mean
ATE, its ratio to the perfect labels' mean when ``perfect`` is among the weights, and the
count within 1 m. ``--min-confidence`` takes one value for all weights or one per entry.

The office set costs about 20 s per run on 2 cores (450 frames), ``b`` about 25 s; 24 +
36 runs per network, as in the rules of segmentation/MODEL_CARD.md, take about half an
hour. The sequences are kept in ``--work`` (default: a temporary directory, removed at
the end) and reused when there.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

BENCH = Path(__file__).resolve().parent
REPO = BENCH.parent
sys.path.insert(0, str(BENCH))

from cross_renderer import RENDERERS  # noqa: E402

from segmentation.data import floorplan_root  # noqa: E402

SEDAR = [sys.executable, "-m", "sedar_jax.cli"]
OFFICE_CONFIG = REPO / "sedar_jax" / "configs" / "demo.yaml"
SHIPPED_WEIGHTS = REPO / "segmentation" / "weights" / "sedar_seg.pt"


def run(cmd: list[str]) -> str:
    """Run a subprocess in the repository; its stdout (raises with its stderr on failure)."""
    done = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    if done.returncode != 0:
        tail = done.stderr.strip().splitlines()[-1:] or ["(no output)"]
        raise RuntimeError(f"{' '.join(cmd)}: exit {done.returncode}: {tail[0]}")
    return done.stdout


def source_sequences(set_name: str, work: Path, office_seeds: list[int], office_frames: int, b_frames: int):
    """[(sequence name, path)] of one set's unlabelled sources, written into ``work`` when missing."""
    out = []
    if set_name == "office":
        for seed in office_seeds:
            path = work / "office" / f"seed{seed}_{office_frames}frames"
            if not (path / "sequence.npz").exists():
                cmd = ["simulate", "--out", str(path), "--frames", str(office_frames), "--columns", "160"]
                run([*SEDAR, *cmd, "--no-range", "--rgb", "--seed", str(seed)])
            out.append((f"seed{seed}", path))
        return out
    script, _frames, sequences = RENDERERS["b"]
    for plan, name, seed in sequences:
        path = work / "b" / f"{name}_{b_frames}frames"
        if not (path / "sequence.npz").exists():
            generator = [sys.executable, str(BENCH / script), str(floorplan_root() / plan), str(path)]
            run([*generator, "--frames", str(b_frames), "--seed", str(seed)])
        out.append((name, path))
    return out


def labelled_copy(source: Path, target: Path, weights: str, min_confidence: float, set_name: str) -> Path:
    """A copy of ``source`` at ``target`` whose labels come from ``weights`` (reused when done)."""
    done = target / ".labelled"
    if done.exists():
        return target
    if target.exists():
        shutil.rmtree(target)
    shutil.copytree(source, target)
    if weights == "perfect":
        if set_name != "office":  # the simulator's own labels are already perfect
            run([*SEDAR, "segment", str(target), "--from-labels", "--quiet"])
    else:
        cmd = [*SEDAR, "segment", str(target), "--min-confidence", str(min_confidence), "--quiet"]
        run(cmd if weights == "shipped" else [*cmd, "--weights", str(Path(weights).resolve())])
    done.touch()
    return target


def localise(sequence: Path, filter_seed: int, set_name: str) -> dict:
    """One room-level ``rays`` run and its score: aligned ATE RMSE (m) and success_1m."""
    est = sequence / f"rays{filter_seed}.tum"
    cmd = [*SEDAR, "localise", str(sequence), "--mode", "rays", "--init", "room", "--seed", str(filter_seed)]
    if set_name == "office":
        cmd += ["--config", str(OFFICE_CONFIG)]
    run([*cmd, "--out", str(est), "--quiet"])
    scored = json.loads(run([*SEDAR, "evaluate", str(sequence / "groundtruth.tum"), str(est), "--json"]))
    return {
        "ate_aligned_m": round(float(scored["aligned"]["rmse"]), 4),
        "success_1m": bool(scored["success_1m"]),
    }


def weights_file(weights: str) -> Path:
    """The state_dict file of a ``--weights`` entry other than ``perfect``."""
    return SHIPPED_WEIGHTS if weights == "shipped" else Path(weights)


def weights_tag(path: Path) -> str:
    """A folder name for a weights file's runs: its stem and a hash of its bytes, so a
    reused ``--work`` never serves one file's labels for another."""
    return f"{path.stem}_{hashlib.sha256(path.read_bytes()).hexdigest()[:10]}"


def summarise(runs: list[dict]) -> list[dict]:
    """Per (weights, set): runs within 1 m, mean aligned ATE and per-sequence means, counts and
    ratios to the perfect labels' mean (when the perfect labels ran on that sequence).

    Args:
        runs: dicts with "weights", "set", "sequence", "ate_aligned_m", "success_1m".
    """

    def mean(values: list[float]) -> float:
        return round(sum(values) / len(values), 4)

    groups: dict[tuple[str, str], dict[str, list[dict]]] = {}
    for r in runs:
        groups.setdefault((r["weights"], r["set"]), {}).setdefault(r["sequence"], []).append(r)
    summaries = []
    for (weights, set_name), by_seq in groups.items():
        perfect = groups.get(("perfect", set_name), {})
        flat = [r for seq_runs in by_seq.values() for r in seq_runs]
        per_sequence = {}
        for name, seq_runs in by_seq.items():
            ate = mean([r["ate_aligned_m"] for r in seq_runs])
            entry = {
                "mean_ate_m": ate,
                "within_1m": sum(r["success_1m"] for r in seq_runs),
                "runs": len(seq_runs),
            }
            if name in perfect:
                reference = mean([r["ate_aligned_m"] for r in perfect[name]])
                entry["ratio_to_perfect"] = round(ate / reference, 3) if reference > 0 else None
            per_sequence[name] = entry
        summaries.append(
            {
                "summary": True,
                "weights": weights,
                "set": set_name,
                "runs": len(flat),
                "within_1m": sum(r["success_1m"] for r in flat),
                "mean_ate_m": mean([r["ate_aligned_m"] for r in flat]),
                "per_sequence": per_sequence,
            }
        )
    return summaries


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--weights", nargs="+", default=["perfect", "shipped"])
    ap.add_argument("--min-confidence", type=float, nargs="+", default=[0.6])
    ap.add_argument("--sets", nargs="+", choices=("office", "b"), default=["office", "b"])
    ap.add_argument("--office-seeds", type=int, nargs="+", default=[0, 1, 2, 3])
    ap.add_argument("--office-filter-seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4, 5])
    ap.add_argument("--b-filter-seeds", type=int, nargs="+", default=list(range(9)))
    ap.add_argument("--office-frames", type=int, default=450)
    ap.add_argument("--b-frames", type=int, default=200)
    ap.add_argument("--work", type=Path, default=None, help="keep the sequences and runs here")
    args = ap.parse_args(argv)
    if len(args.min_confidence) not in (1, len(args.weights)):
        ap.error(f"--min-confidence: give 1 value or {len(args.weights)} (one per --weights entry)")
    confidences = args.min_confidence * (len(args.weights) if len(args.min_confidence) == 1 else 1)
    for weights in args.weights:
        if weights not in ("perfect", "shipped") and not Path(weights).is_file():
            ap.error(f"--weights {weights}: no such file")

    try:
        runs = all_runs(args, confidences)
    except RuntimeError as exc:  # a failed subprocess: its one line (the runs so far are printed)
        print(f"bench/rgb_runs.py: error: {exc}", file=sys.stderr)
        return 1
    for line in summarise(runs):
        print(json.dumps(line), flush=True)
    return 0


def all_runs(args: argparse.Namespace, confidences: list[float]) -> list[dict]:
    """Every run of ``args``' weights, sets and seeds, each printed as one JSON line when done."""
    runs: list[dict] = []
    with tempfile.TemporaryDirectory() as tmp:
        work = (args.work or Path(tmp)).resolve()  # the subprocesses run in the repository
        for set_name in args.sets:
            sources = source_sequences(set_name, work, args.office_seeds, args.office_frames, args.b_frames)
            for weights, confidence in zip(args.weights, confidences, strict=True):
                tag = "perfect" if weights == "perfect" else weights_tag(weights_file(weights))
                for name, source in sources:
                    target = work / "runs" / f"{tag}_mc{confidence}" / set_name / source.name
                    labelled = labelled_copy(source, target, weights, confidence, set_name)
                    filter_seeds = args.office_filter_seeds if set_name == "office" else args.b_filter_seeds
                    for seed in filter_seeds:
                        record = {"weights": weights, "min_confidence": confidence, "set": set_name}
                        record |= {
                            "sequence": name,
                            "filter_seed": seed,
                            **localise(labelled, seed, set_name),
                        }
                        runs.append(record)
                        print(json.dumps(record), flush=True)
    return runs


if __name__ == "__main__":
    sys.exit(main())
