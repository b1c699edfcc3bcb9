"""TUM trajectory files: ``stamp x y z qx qy qz qw`` per line (what evo reads).

Planar poses only: z = 0 on write and the rotation is a yaw about +z. On read, a
quaternion must be unit length (within 1e-3) and is converted to yaw.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from sedar_jax.errors import InputError
from sedar_jax.io.atomic import atomic_write_text


def yaw_to_quaternion(yaw: np.ndarray) -> np.ndarray:
    """f64[T] yaw (rad) -> f64[T, 4] (qx, qy, qz, qw)."""
    yaw = np.asarray(yaw, np.float64)
    q = np.zeros((*yaw.shape, 4))
    q[..., 2] = np.sin(yaw / 2)
    q[..., 3] = np.cos(yaw / 2)
    return q


def quaternion_to_yaw(q: np.ndarray) -> np.ndarray:
    """f64[T, 4] (qx, qy, qz, qw) -> f64[T] yaw about +z (rad)."""
    qx, qy, qz, qw = (q[..., i] for i in range(4))
    return np.arctan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))


def format_tum(stamps: np.ndarray, poses: np.ndarray) -> str:
    """TUM text for f64[T] stamps (s) and f64[T, 3] poses (x, y, yaw)."""
    stamps = np.asarray(stamps, np.float64)
    poses = np.asarray(poses, np.float64)
    if poses.ndim != 2 or poses.shape[1] != 3 or stamps.shape != (poses.shape[0],):
        raise ValueError(f"need stamps (T,) and poses (T, 3), got {stamps.shape}, {poses.shape}")
    if not (np.all(np.isfinite(poses)) and np.all(np.isfinite(stamps))):
        raise ValueError("refusing to write a non-finite pose or stamp")
    quats = yaw_to_quaternion(poses[:, 2])
    lines = [
        f"{t:.9f} {p[0]:.9f} {p[1]:.9f} 0.000000000 {q[0]:.9f} {q[1]:.9f} {q[2]:.9f} {q[3]:.9f}"
        for t, p, q in zip(stamps, poses, quats, strict=True)
    ]
    return "\n".join(lines) + "\n"


def write_tum(path: str | Path, stamps: np.ndarray, poses: np.ndarray) -> None:
    """Write a TUM file atomically (stamps and values with 9 decimals)."""
    atomic_write_text(path, format_tum(stamps, poses))


def read_tum(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a TUM file -> (f64[T] stamps, f64[T, 3] x, y, yaw).

    Blank lines and lines starting with ``#`` are skipped. Raises :class:`InputError`
    naming the file and line for a wrong column count, a non-numeric or non-finite
    value, a non-unit quaternion or non-increasing stamps.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise InputError(path, "", "file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(path, "", f"cannot read file ({exc.__class__.__name__})") from None
    rows = []
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        parts = stripped.replace(",", " ").split()
        if len(parts) != 8:
            raise InputError(
                path, f"line {number}", f"expected 8 columns (stamp x y z qx qy qz qw), got {len(parts)}"
            )
        try:
            values = [float(p) for p in parts]
        except ValueError:
            raise InputError(path, f"line {number}", "non-numeric value") from None
        if not all(math.isfinite(v) for v in values):
            raise InputError(path, f"line {number}", "non-finite value")
        norm = math.sqrt(sum(v * v for v in values[4:]))
        if abs(norm - 1.0) > 1e-3:
            raise InputError(path, f"line {number}", f"quaternion is not unit length (norm {norm:.4f})")
        rows.append(values)
    if not rows:
        raise InputError(path, "", "no poses in file")
    data = np.asarray(rows, np.float64)
    stamps = data[:, 0]
    if np.any(np.diff(stamps) <= 0):
        bad = int(np.argmax(np.diff(stamps) <= 0)) + 1
        raise InputError(path, f"pose {bad}", "stamps are not strictly increasing")
    yaw = quaternion_to_yaw(data[:, 4:8] / np.linalg.norm(data[:, 4:8], axis=1, keepdims=True))
    return stamps, np.column_stack([data[:, 1], data[:, 2], yaw])
