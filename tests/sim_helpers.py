"""Small simulated sequences for the filter's end-to-end tests."""

from __future__ import annotations

import numpy as np

from sedar_jax.io.maps import SemanticMap
from sedar_jax.io.sequence import Sequence
from sedar_jax.sim.sensor import SedarCamera, make_world, simulate_scans
from sedar_jax.sim.trajectory import noisy_odometry

RATE_HZ = 5.0


def straight_run(semantic_map: SemanticMap, start: tuple[float, float], end: tuple[float, float],
                 seed: int, speed: float = 0.4, num_columns: int = 64) -> Sequence:
    """A straight drive from ``start`` to ``end`` (metres), scanned by the simulator's
    own sensor (independent raycaster) in a world with no furniture, doors in place."""
    rng = np.random.default_rng(seed)
    length = float(np.hypot(end[0] - start[0], end[1] - start[1]))
    num_frames = int(length / (speed / RATE_HZ)) + 1
    t = np.linspace(0.0, 1.0, num_frames)
    heading = np.arctan2(end[1] - start[1], end[0] - start[0])
    poses = np.column_stack([start[0] + t * (end[0] - start[0]), start[1] + t * (end[1] - start[1]),
                             np.full(num_frames, heading)])
    world = make_world(semantic_map, rng, furniture=False, door_shift_m=0.0)
    camera = SedarCamera(num_columns=num_columns)
    scans = simulate_scans(world, poses, rng, camera)
    odom = noisy_odometry(poses, rng)
    return Sequence(
        stamp=1.7e9 + np.arange(num_frames) / RATE_HZ,
        odom=odom,
        bearing=camera.bearings(),
        label=scans.label,
        range=scans.range,
        range_max=float(camera.range_max_m),
        sensor_offset=np.zeros(3, np.float32),
        map=semantic_map,
        groundtruth=poses,
        directory=None,
    )
