"""Simulation (numpy/scipy/opencv only, never jax): floorplans, trajectories, SeDAR sensor.

* :mod:`~sedar_jax.sim.office`: procedural offices (:func:`generate_office`), a small
  look-alike building, a straight corridor, and the shipped default office.
* :mod:`~sedar_jax.sim.trajectory`: room-to-room trajectories and noisy odometry.
* :mod:`~sedar_jax.sim.sensor`: the world (map + furniture + moved doors) and the
  SeDAR camera with its own exact grid raycaster.
* :mod:`~sedar_jax.sim.simulate`: all of it, end to end, into a
  :class:`~sedar_jax.io.sequence.Sequence`.
"""

from sedar_jax.sim.office import (
    DEFAULT_OFFICE_SEED,
    default_office_path,
    generate_corridor,
    generate_office,
    generate_office_layout,
    generate_small_building,
)
from sedar_jax.sim.sensor import SedarCamera, World, add_furniture, cast_rays, column_bearings, make_world
from sedar_jax.sim.simulate import Simulation, simulate, simulate_sequence, write_sequence_dir
from sedar_jax.sim.trajectory import MotionLimits, free_space, noisy_odometry, simulate_trajectory

__all__ = [
    "DEFAULT_OFFICE_SEED",
    "MotionLimits",
    "SedarCamera",
    "Simulation",
    "World",
    "add_furniture",
    "cast_rays",
    "column_bearings",
    "default_office_path",
    "free_space",
    "generate_corridor",
    "generate_office",
    "generate_office_layout",
    "generate_small_building",
    "make_world",
    "noisy_odometry",
    "simulate",
    "simulate_sequence",
    "simulate_trajectory",
    "write_sequence_dir",
]
