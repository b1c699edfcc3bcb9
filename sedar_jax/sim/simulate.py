"""End-to-end sequence simulation: world, trajectory, odometry, SeDAR scans.

``simulate_sequence(map, seed)`` is deterministic per seed. The seed is split
(``numpy.random.SeedSequence.spawn``) into one stream per stage (world, trajectory,
kidnap destination, odometry, sensor), so e.g. changing the camera's noise leaves the
trajectory and the furniture where they were.

The ground truth is the base pose in the *map* frame. The robot drives in the world
(:func:`~sedar_jax.sim.sensor.make_world`): around its furniture and through its
(shifted) doors; with a scale error its odometry and ranges are in world metres,
``scale`` times the map's (its speed limits stay in map metres per second).

A *kidnapping* (``kidnap_at=k``): at frame k the robot is carried to another room
(not the corridors, at least 5 m away where the map allows). The ground truth jumps; the odometry
increment from frame k - 1 to k is exactly zero, since the wheels did not turn.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sedar_jax.io.maps import SemanticMap
from sedar_jax.io.sequence import Sequence, save_sequence
from sedar_jax.sim.sensor import Scans, SedarCamera, World, make_world, simulate_scans
from sedar_jax.sim.trajectory import (
    FRAME_RATE_HZ,
    MotionLimits,
    Trajectory,
    free_space,
    noisy_odometry,
    simulate_trajectory,
)


@dataclass(frozen=True, eq=False)
class Simulation:
    """A simulated sequence and the truth behind it.

    Attributes:
        sequence: what a robot would have logged (+ ground truth).
        world: the world the robot drove in.
        trajectory: the ground-truth trajectory (map frame).
        scans: the scans with their noise-free truth.
        kidnap_at: the frame of the kidnapping, or None.
    """

    sequence: Sequence
    world: World
    trajectory: Trajectory
    scans: Scans
    kidnap_at: int | None


def simulate(
    semantic_map: SemanticMap,
    seed: int,
    *,
    num_frames: int | None = None,
    duration_s: float | None = None,
    num_goals: int = 6,
    num_columns: int = 64,
    range_mode: str = "depth",
    furniture: bool | int = True,
    door_shift_m: float | tuple[float, float] = (0.1, 0.3),
    scale_error: float = 0.0,
    doors_open: bool | float = False,
    kidnap_at: int | None = None,
    rate_hz: float = FRAME_RATE_HZ,
    sensor_offset: tuple[float, float, float] = (0.0, 0.0, 0.0),
    camera: SedarCamera | None = None,
    limits: MotionLimits | None = None,
    odometry_noise: dict | None = None,
    upsample: int = 2,
) -> Simulation:
    """Simulate a sequence and keep the world, trajectory and true scans.

    Args:
        semantic_map: the floorplan (the sequence's map).
        seed: the only source of randomness.
        num_frames: T. Default: as many frames as ``num_goals`` legs take.
        duration_s: alternative to ``num_frames``, seconds.
        num_goals: legs (room-to-room drives) when the length is not given.
        num_columns: K, scanline columns.
        range_mode: "depth" (Kinect ranges) or "none" (RGB only, ranges all NaN).
        furniture, door_shift_m, scale_error, doors_open, upsample: the world's differences from
            the map (see :func:`~sedar_jax.sim.sensor.make_world`).
        kidnap_at: frame (1 <= k < T) at which the robot is carried elsewhere.
        rate_hz: frame rate, Hz.
        sensor_offset: camera pose (x, y m, theta rad) in the base frame.
        camera: camera and scan-extraction model; default ``SedarCamera(num_columns)``.
        limits: speed limits of the robot.
        odometry_noise: keyword arguments of
            :func:`~sedar_jax.sim.trajectory.noisy_odometry` (alphas, drifts, origin).
        upsample: fine world cells per map cell.

    Returns:
        The :class:`Simulation`.
    """
    streams = [np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(5)]
    rng_world, rng_traj, rng_kidnap, rng_odom, rng_sensor = streams
    camera = camera or SedarCamera(num_columns=num_columns)
    if camera.num_columns != num_columns:
        raise ValueError(f"camera.num_columns {camera.num_columns} != num_columns {num_columns}")
    if num_frames is None and duration_s is not None:
        num_frames = int(np.floor(duration_s * rate_hz)) + 1

    world = make_world(
        semantic_map,
        rng_world,
        furniture,
        door_shift_m,
        scale_error,
        doors_open=doors_open,
        upsample=upsample,
    )
    space = free_space(world.as_map())
    if kidnap_at is None:
        trajectory = simulate_trajectory(
            semantic_map,
            rng_traj,
            num_frames=num_frames,
            num_goals=num_goals,
            rate_hz=rate_hz,
            limits=limits,
            space=space,
        )
        unseen = None
    else:
        if kidnap_at < 1 or (num_frames is not None and kidnap_at >= num_frames):
            raise ValueError(f"kidnap_at must be in 1..T-1, got {kidnap_at} (T = {num_frames})")
        before = simulate_trajectory(
            semantic_map, rng_traj, num_frames=kidnap_at, rate_hz=rate_hz, limits=limits, space=space
        )
        after = simulate_trajectory(
            semantic_map,
            rng_kidnap,
            num_frames=None if num_frames is None else num_frames - kidnap_at,
            num_goals=num_goals,
            rate_hz=rate_hz,
            limits=limits,
            space=space,
            start_away_from=(float(before.pose[-1, 0]), float(before.pose[-1, 1])),
            t0=float(before.stamp[-1]) + 1.0 / rate_hz,
        )
        trajectory = Trajectory(
            stamp=np.concatenate([before.stamp, after.stamp]),
            pose=np.concatenate([before.pose, after.pose]),
            regions=before.regions + after.regions,
            length_m=before.length_m + after.length_m,
        )
        unseen = np.zeros(trajectory.stamp.shape[0], bool)
        unseen[kidnap_at] = True

    # Wheels measure the world, which is `scale` times the map.
    world_pose = trajectory.pose.copy()
    world_pose[:, :2] *= world.scale
    odom = noisy_odometry(world_pose, rng_odom, unseen=unseen, **(odometry_noise or {}))
    scans = simulate_scans(world, trajectory.pose, rng_sensor, camera, sensor_offset, range_mode)
    range_max = camera.range_max_m if range_mode == "depth" else camera.label_max_m
    sequence = Sequence(
        stamp=trajectory.stamp,
        odom=odom,
        bearing=camera.bearings(),
        label=scans.label,
        range=scans.range,
        range_max=float(range_max),
        sensor_offset=np.asarray(sensor_offset, np.float32),
        map=semantic_map,
        groundtruth=trajectory.pose,
        directory=None,
    )
    return Simulation(sequence=sequence, world=world, trajectory=trajectory, scans=scans, kidnap_at=kidnap_at)


def simulate_sequence(
    semantic_map: SemanticMap,
    seed: int,
    num_frames: int | None = None,
    *,
    duration_s: float | None = None,
    num_columns: int = 64,
    range_mode: str = "depth",
    kidnap_at: int | None = None,
    **options: object,
) -> Sequence:
    """Simulate a SeDAR sequence in ``semantic_map``, deterministic per ``seed``.

    ``range_max`` of the result is the camera's depth limit (4.5 m) with
    ``range_mode="depth"`` and its label range (10 m) with ``"none"``: the farthest
    anything in the sequence was observed.

    Args:
        semantic_map: the floorplan.
        seed: the only source of randomness.
        num_frames: T (default: the length of six room-to-room legs).
        duration_s: alternative to ``num_frames``, seconds.
        num_columns: K.
        range_mode: "depth" or "none".
        kidnap_at: frame at which the robot is carried to another room.
        **options: the other keyword arguments of :func:`simulate` (furniture,
            door_shift_m, scale_error, rate_hz, sensor_offset, camera, ...).

    Returns:
        The :class:`~sedar_jax.io.sequence.Sequence` (with ground truth, no directory).
    """
    return simulate(
        semantic_map,
        seed,
        num_frames=num_frames,
        duration_s=duration_s,
        num_columns=num_columns,
        range_mode=range_mode,
        kidnap_at=kidnap_at,
        **options,
    ).sequence


def write_sequence_dir(seq: Sequence, directory: str | Path) -> Path:
    """Write ``seq`` as a sequence directory (map, sequence.npz, groundtruth.tum)."""
    return save_sequence(seq, directory)
