"""Changing a FilterParams value must never recompile the jitted step or scan.

Compilations are counted twice over: the jitted functions' own cache sizes, and JAX's
``jax_log_compiles`` log records of the filter's programs (``jit(step)``, ``jit(run)``).
Eager one-off casts (``jit(convert_element_type)`` when ``with_params`` first meets a
float64 or a list) are not the filter recompiling and are not counted.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import tiny_maps

from sedar_jax.api import Localiser
from sedar_jax.config import Settings
from sedar_jax.pf.filter import FilterState, FrameInput, build_step

NUM_BEAMS = 8
NUM_FRAMES = 4


FILTER_PROGRAMS = ("jit(step)", "jit(run)")


class CompileLog(logging.Handler):
    """Collects the names in JAX's "Compiling ..." log records."""

    def __init__(self) -> None:
        super().__init__(level=logging.DEBUG)
        self.messages: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        message = record.getMessage()
        if message.startswith("Compiling"):
            self.messages.append(message.split(" with ")[0])

    @property
    def filter_compiles(self) -> list[str]:
        """The records that compiled the filter's step or scan."""
        return [m for m in self.messages if any(name in m for name in FILTER_PROGRAMS)]


@pytest.fixture
def compile_log() -> Iterator[CompileLog]:
    handler = CompileLog()
    logger = logging.getLogger("jax")
    previous = jax.config.jax_log_compiles
    logger.addHandler(handler)
    jax.config.update("jax_log_compiles", True)
    try:
        yield handler
    finally:
        jax.config.update("jax_log_compiles", previous)
        logger.removeHandler(handler)


@pytest.fixture(scope="module")
def setup() -> tuple[Localiser, FilterState, FrameInput]:
    settings = Settings(max_particles=64, min_particles=16, max_beams=NUM_BEAMS)
    bearing = np.linspace(-1.5, 1.5, NUM_BEAMS).astype(np.float32)
    loc = Localiser(tiny_maps.box_room(), "range-combined", bearing, 4.0, settings)
    state = loc.init_global(jax.random.key(0))
    rng = np.random.default_rng(0)
    odom = np.c_[np.linspace(0, 1.5, NUM_FRAMES), np.zeros(NUM_FRAMES), np.linspace(0, 0.6, NUM_FRAMES)]
    label = rng.choice([0, tiny_maps.WALL, tiny_maps.DOOR, tiny_maps.WINDOW], (NUM_FRAMES, NUM_BEAMS))
    ranges = rng.uniform(0.3, 3.0, (NUM_FRAMES, NUM_BEAMS)).astype(np.float32)
    frames = loc.frames(odom, label, ranges)
    return loc, state, frames


def _changed_params(loc: Localiser) -> list:
    """Param sets that differ only in values, given the way users give them: Python
    floats and ints, numpy float64, lists."""
    return [
        loc.with_params(ghost_factor=1.0),
        loc.with_params(ghost_factor=0),
        loc.with_params(w_occ=0.5, w_lbl=0.5),
        loc.with_params(alphas=[0.1, 0.05, 0.1, 0.05, 0.0]),
        loc.with_params(sigma_hit=np.float64(0.3), z_hit=0.9, z_rand=0.1),
        loc.with_params(sensor_offset=(0.1, 0.0, 0.2)),
    ]


def test_step_does_not_recompile_on_new_params(setup: tuple, compile_log: CompileLog) -> None:
    loc, state, frames = setup
    frame = jax.tree.map(lambda a: a[1], frames)  # a frame with motion: alphas and ghost_factor matter
    key = jax.random.key(1)
    loc.step(key, state, frame.odom_delta, frame.label, frame.range, True)  # compile once
    assert loc._step._cache_size() == 1
    compile_log.messages.clear()
    poses = []
    for params in _changed_params(loc):
        new, _ = loc.step(key, state, frame.odom_delta, frame.label, frame.range, True, params=params)
        poses.append(np.asarray(new.pose))
    assert compile_log.filter_compiles == []
    assert loc._step._cache_size() == 1
    # the new values were used (each run moved the particles differently)
    assert len({p.tobytes() for p in poses}) == len(poses)


def test_scan_does_not_recompile_on_new_params(setup: tuple, compile_log: CompileLog) -> None:
    loc, state, frames = setup
    key = jax.random.key(2)
    loc.run(key, state, frames)
    assert loc._run._cache_size() == 1
    compile_log.messages.clear()
    finals = []
    for params in _changed_params(loc):
        final, _ = loc.run(key, state, frames, params=params)
        finals.append(np.asarray(final.pose))
    assert compile_log.filter_compiles == []
    assert loc._run._cache_size() == 1
    assert len({p.tobytes() for p in finals}) == len(finals)


def test_built_step_does_not_recompile_on_new_param_arrays(setup: tuple, compile_log: CompileLog) -> None:
    loc, state, frames = setup
    step = jax.jit(build_step(loc.config, loc.bearing))
    frame = jax.tree.map(lambda a: a[0], frames)
    key = jax.random.key(3)
    step(key, state, frame, loc.fields, loc.params)
    # control: a fresh jit does compile, and the log sees it
    assert compile_log.filter_compiles == ["Compiling jit(step)"]
    changes = (
        {"ghost_factor": jnp.float32(0.5)},
        {"w_occ": jnp.float32(0.9), "w_lbl": jnp.float32(0.1)},
        {"alphas": jnp.full(5, 0.3, jnp.float32)},
    )
    for change in changes:
        step(key, state, frame, loc.fields, loc.params._replace(**change))
    assert step._cache_size() == 1
    assert compile_log.filter_compiles == ["Compiling jit(step)"]
