"""High-level Python API: build a filter for a map and a sensor, run it on a sequence
or feed it one frame at a time (online, as a robot would).

Example::

    import jax
    from sedar_jax.api import Localiser
    from sedar_jax.config import Settings
    from sedar_jax.io.sequence import load_sequence

    seq = load_sequence("my_sequence/")
    loc = Localiser.for_sequence(seq, mode="rays", settings=Settings(max_particles=20000))
    result = loc.run_sequence(jax.random.key(0), seq, init="global")
    print(result.poses[-1], result.info["localised"][-1])
"""

from __future__ import annotations

import dataclasses
import functools
import os
import warnings
from collections.abc import Callable
from collections.abc import Sequence as SequenceABC
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from sedar_jax.config import (
    FilterConfig,
    FilterParams,
    Settings,
    for_mode,
    make_config,
    make_params,
    settings_from_mapping,
)
from sedar_jax.errors import InputError
from sedar_jax.fields import FieldsReport, MapFields, build_fields
from sedar_jax.io.maps import SemanticMap
from sedar_jax.pf.filter import (
    FilterState,
    FrameInput,
    StepInfo,
    build_run,
    build_step,
    init_gaussian,
    init_global,
    odometry_glitch,
)
from sedar_jax.pf.ray_doors import attach_door_table, num_doors
from sedar_jax.pf.ray_lut import LUT_MAX_MB, attach_first_hit_table, table_megabytes
from sedar_jax.pf.sensors import BeamTables, beam_tables
from sedar_jax.progress import Progress

#: Heading bins of the directional ray clearance table (B bytes per map cell).
RAY_BINS = 32
ROOM_INIT_STD = (2.0, 2.0, 2.0)  # the paper's room-level start: 2 m, 2 m, 2 rad


#: metres: the thinnest wall a map at a finer resolution is assumed to draw (walls are
#: built thicker than this); the ghost prior's path samples should not skip one.
THINNEST_WALL_M = 0.05


def enable_compilation_cache(directory: str | os.PathLike | None = None) -> None:
    """Turn on JAX's persistent compilation cache (compiles are slow on 2 cores)."""
    directory = directory or os.environ.get("SEDAR_JAX_CACHE") or Path.home() / ".cache" / "sedar_jax" / "jax"
    Path(directory).mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(directory))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)


def odometry_deltas(odom: np.ndarray) -> np.ndarray:
    """Per-frame motion in the previous frame's base frame, computed in float64.

    Args:
        odom: f64[T, 3] absolute odometry x, y (m), theta (rad), fixed odom frame.

    Returns:
        f32[T, 3] deltas; row 0 is zero. Only relative motion is used, so the
        (possibly large) absolute odometry values never reach float32.
    """
    odom = np.asarray(odom, np.float64)
    d = np.zeros_like(odom)
    dx, dy = np.diff(odom[:, 0]), np.diff(odom[:, 1])
    c, s = np.cos(odom[:-1, 2]), np.sin(odom[:-1, 2])
    d[1:, 0] = c * dx + s * dy
    d[1:, 1] = -s * dx + c * dy
    d[1:, 2] = (np.diff(odom[:, 2]) + np.pi) % (2 * np.pi) - np.pi
    return d.astype(np.float32)


@dataclass
class RunResult:
    """Output of :meth:`Localiser.run_sequence`.

    Attributes:
        stamps: f64[T] frame stamps (s).
        poses: f64[T, 3] estimate after each frame (x, y, theta; map frame).
        covariance: f64[T, 3, 3].
        info: per-frame diagnostics as numpy arrays (fields of :class:`StepInfo`).
        final_state: the filter state after the last frame.
    """

    stamps: np.ndarray
    poses: np.ndarray
    covariance: np.ndarray
    info: dict[str, np.ndarray]
    final_state: FilterState


def _check_scan_arrays(
    label: np.ndarray,
    range_: np.ndarray,
    num_columns: int,
    source: str,
    num_frames: int | None = None,
    class_ids: SequenceABC[int] | None = None,
) -> None:
    """Shapes (K,) for one frame or (T, K) for ``num_frames`` frames; integer labels that
    are 0 or among ``class_ids``; no negative range (as :func:`load_sequence` checks)."""
    expected = (num_columns,) if num_frames is None else (num_frames, num_columns)
    if label.shape != expected or range_.shape != expected:
        raise InputError(
            source,
            "label/range",
            f"expected shape {expected} (K = {num_columns}), got {label.shape}, {range_.shape}",
        )
    if label.dtype.kind not in "iub":
        raise InputError(source, "label", f"expected integer class ids, got dtype {label.dtype}")
    if class_ids is not None:
        unknown = sorted(set(np.unique(label).tolist()) - {0} - set(class_ids))
        if unknown:
            raise InputError(source, "label", f"label ids {unknown} are not among the map's classes")
    with np.errstate(invalid="ignore"):
        if np.any(range_ < 0):
            raise InputError(source, "range", "negative range (NaN means no range)")


def check_map_suits_mode(semantic_map: SemanticMap, mode: str) -> None:
    """Raise :class:`InputError` if ``mode`` needs map labels that ``semantic_map`` lacks.

    Every mode but ``amcl`` scores the observed labels against the map's classes; on a
    map with no labelled cell (a map.yaml without ``labels``) it would run on odometry
    alone and say nothing.
    """
    if mode != "amcl" and not np.any(semantic_map.labels):
        raise InputError(
            semantic_map.source,
            "labels",
            f"no map cell carries a class id (no labels image, or one that is all 0); mode {mode} "
            "scores labels against the map's classes (amcl needs none)",
        )


class Localiser:
    """A SeDAR filter bound to one map, one sensor layout and one configuration.

    The compiled step and scan are cached on the instance: changing ``params`` (a
    :class:`FilterParams`) never recompiles; changing the config makes a new Localiser.
    """

    def __init__(
        self,
        semantic_map: SemanticMap,
        mode: str,
        bearing: np.ndarray,
        range_max: float,
        settings: Settings | None = None,
        sensor_offset: np.ndarray | None = None,
        fixed_particles: bool = False,
        init_region: np.ndarray | None = None,
    ) -> None:
        if settings is not None and not isinstance(settings, Settings):
            raise InputError("argument", "settings", f"expected a Settings, got {type(settings).__name__}")
        # A Settings built in code has not been range-checked as a config file is.
        settings = settings_from_mapping(dataclasses.asdict(settings or Settings()), "settings", Settings())
        self.settings = for_mode(settings, mode)
        self.map = semantic_map
        check_map_suits_mode(semantic_map, mode)
        self.bearing = np.asarray(bearing, np.float32)
        if self.bearing.ndim != 1 or self.bearing.size == 0 or not np.all(np.isfinite(self.bearing)):
            raise InputError("argument", "bearing", f"expected K >= 1 finite bearings (rad), got {bearing!r}")
        self.range_max = float(range_max)
        if not (np.isfinite(self.range_max) and self.range_max > 0):
            raise InputError("argument", "range_max", f"must be finite and > 0, got {range_max!r}")
        offset = np.zeros(3) if sensor_offset is None else sensor_offset
        self.sensor_offset = np.asarray(offset, np.float32)
        if self.sensor_offset.shape != (3,) or not np.all(np.isfinite(self.sensor_offset)):
            raise InputError("argument", "sensor_offset", f"expected (x, y, theta), got {sensor_offset!r}")
        if mode == "rays" and self.settings.ray_method == "lut":
            size_mb = table_megabytes(semantic_map.height, semantic_map.width, self.settings.ray_lut_bins)
            if size_mb > LUT_MAX_MB:
                warnings.warn(
                    f"ray_lut: the first-hit table would take {size_mb:.0f} MB (> {LUT_MAX_MB:.0f} MB); "
                    'using ray_method "directional" (exact, slower) instead',
                    stacklevel=2,
                )
                self.settings = dataclasses.replace(self.settings, ray_method="directional")
        self.config: FilterConfig = make_config(self.settings, mode, fixed_particles)
        directional = self.config.mode == "rays" and self.config.ray_method == "directional"
        fields_np, self.report = build_fields(
            semantic_map, init_region, ray_bins=RAY_BINS if directional else 0
        )
        self.fields: MapFields = jax.device_put(fields_np)
        if self.config.mode == "rays" and self.config.ray_method == "lut":
            self.fields = attach_first_hit_table(self.fields, self.settings.ray_lut_bins)
        if self.config.mode == "rays" and self.config.ray_doors != "closed":
            self.fields = attach_door_table(self.fields, self.settings.ray_lut_bins)
        self.params: FilterParams = jax.device_put(
            make_params(self.settings, self.report.class_names, self.range_max, self.sensor_offset, mode)
        )
        self._step = jax.jit(build_step(self.config, self.bearing))
        self._init_global = jax.jit(init_global, static_argnums=(2, 3))
        self._init_gaussian = jax.jit(init_gaussian, static_argnums=(3, 4, 5))
        self._run = jax.jit(build_run(self.config, self.bearing))
        self._make_tables = jax.jit(functools.partial(beam_tables, config=self.config))
        self._tables: tuple[FilterParams, BeamTables] | None = None

    @classmethod
    def for_sequence(
        cls, sequence: Any, mode: str, settings: Settings | None = None, **kwargs: Any
    ) -> Localiser:
        """A Localiser for a loaded :class:`sedar_jax.io.sequence.Sequence`."""
        return cls(
            sequence.map,
            mode,
            sequence.bearing,
            float(sequence.range_max),
            settings,
            sensor_offset=sequence.sensor_offset,
            **kwargs,
        )

    @property
    def fields_report(self) -> FieldsReport:
        return self.report

    def with_params(self, **changes: Any) -> FilterParams:
        """A copy of the params with some leaves replaced (cast to float32; each of the
        shape it had, finite). A new params object never recompiles the step or the scan."""
        replaced = {}
        for name, value in changes.items():
            if name not in FilterParams._fields:
                valid = ", ".join(FilterParams._fields)
                raise InputError("argument", name, f"not a filter parameter; valid: {valid}")
            try:
                array = np.asarray(value, np.float32)
            except (TypeError, ValueError):
                raise InputError("argument", name, f"expected numbers, got {value!r}") from None
            old = getattr(self.params, name)
            if array.shape != old.shape:
                raise InputError("argument", name, f"expected shape {tuple(old.shape)}, got {array.shape}")
            # finite wherever the current value is (NaN sigma_label slots mean "unset")
            if not np.all(np.isfinite(array) | ~np.isfinite(np.asarray(old))):
                raise InputError("argument", name, f"must be finite, got {value!r}")
            replaced[name] = jnp.asarray(array)
        return self.params._replace(**replaced)

    def init_global(self, key: jax.Array, num_particles: int | None = None) -> FilterState:
        """Uniform over the building's free space (all ``max_particles`` by default)."""
        return self._init_global(key, self.fields, self.config, self._checked_count(num_particles))

    def _checked_count(self, num_particles: int | None) -> int | None:
        capacity = self.config.capacity
        if num_particles is not None and not 1 <= num_particles <= capacity:
            raise InputError(
                "argument",
                "num_particles",
                f"must be within 1-{capacity} (the capacity), got {num_particles}",
            )
        return num_particles

    def init_pose(
        self,
        key: jax.Array,
        mean: SequenceABC[float],
        std: SequenceABC[float] = ROOM_INIT_STD,
        num_particles: int | None = None,
    ) -> FilterState:
        """Gaussian around ``mean`` (x, y, theta) with ``std`` (m, m, rad)."""
        mean_arr = np.asarray(mean, np.float64)
        if mean_arr.shape != (3,) or not np.all(np.isfinite(mean_arr)):
            raise InputError("argument", "init pose", f"expected three finite numbers, got {mean!r}")
        std_arr = np.asarray(std, np.float64)
        if std_arr.shape != (3,) or not np.all(np.isfinite(std_arr) & (std_arr >= 0)):
            raise InputError("argument", "init std", f"expected three finite numbers >= 0, got {std!r}")
        return self._init_gaussian(
            key,
            jnp.asarray(mean_arr, jnp.float32),
            jnp.asarray(std_arr, jnp.float32),
            self.config,
            self._checked_count(num_particles),
            num_doors(self.fields),
        )

    def step(
        self,
        key: jax.Array,
        state: FilterState,
        odom_delta: np.ndarray,
        label: np.ndarray,
        range_: np.ndarray,
        force_update: bool = False,
        params: FilterParams | None = None,
    ) -> tuple[FilterState, StepInfo]:
        """Online use: feed one frame (odometry step since the previous frame, in its
        base frame, plus the scan) and get the new state and this frame's info."""
        label = np.asarray(label)
        range_ = np.asarray(range_, np.float32)
        _check_scan_arrays(label, range_, self.bearing.shape[0], "frame", class_ids=self.map.classes)
        if np.shape(odom_delta) != (3,):
            raise InputError(
                "frame", "odom_delta", f"expected (dx, dy, dtheta), got shape {np.shape(odom_delta)}"
            )
        if np.ndim(force_update) != 0:
            raise InputError("frame", "force_update", "expected one bool")
        if not isinstance(state, FilterState) or state.pose.shape[0] != self.config.capacity:
            raise InputError(
                "argument",
                "state",
                f"expected a FilterState of this Localiser (capacity {self.config.capacity})",
            )
        frame = FrameInput(
            jnp.asarray(odom_delta, jnp.float32),
            jnp.asarray(label, jnp.int32),
            jnp.asarray(range_),
            jnp.asarray(force_update),
        )
        params = params if params is not None else self.params
        return self._step(key, state, frame, self.fields, params, self._beam_tables(params))

    def _beam_tables(self, params: FilterParams) -> BeamTables:
        """The per-cell beam scores of ``params``, kept for the last params object seen:
        an online caller passes the same params every frame, and a run builds its own."""
        if self._tables is None or self._tables[0] is not params:
            self._tables = (params, self._make_tables(self.fields, params))
        return self._tables[1]

    def frames(self, odom: np.ndarray, label: np.ndarray, range_: np.ndarray) -> FrameInput:
        """Stack a sequence's arrays into the scan's input (frame 0 is forced to update).

        Args: odom f64[T, 3]; label int[T, K] and range f32[T, K] with this Localiser's K.
        """
        odom = np.asarray(odom, np.float64)
        if odom.ndim != 2 or odom.shape[1:] != (3,) or odom.shape[0] < 1:
            raise InputError("argument", "odom", f"expected shape (T, 3), got {odom.shape}")
        num_frames = odom.shape[0]
        label, range_ = np.asarray(label), np.asarray(range_, np.float32)
        _check_scan_arrays(label, range_, self.bearing.shape[0], "argument", num_frames, self.map.classes)
        force = np.zeros(num_frames, bool)
        force[0] = True
        deltas = odometry_deltas(odom)
        self._warn_coarse_ghost_path(deltas)
        return FrameInput(
            jnp.asarray(deltas),
            jnp.asarray(label, jnp.int32),
            jnp.asarray(range_),
            jnp.asarray(force),
        )

    def _warn_coarse_ghost_path(self, deltas: np.ndarray) -> None:
        """Warn when the ghost prior's samples along one update's motion (at most the
        update gate's distance plus the longest frame step, metres) fall more than 1.5x
        further apart than the thinnest wall the map can draw (one cell, and walls are at
        least :data:`THINNEST_WALL_M` thick): a particle crossing it square on then
        escapes its penalty a third of the time or more."""
        config = self.config
        if not (config.use_ghost_prior and config.ghost_along_path) or len(deltas) < 2:
            return
        steps = np.hypot(deltas[1:, 0], deltas[1:, 1])
        # the filter drops a glitch's step rather than moving by it
        kept = ~np.asarray(odometry_glitch(deltas[1:], self.settings.odom_jump_d, self.settings.odom_jump_a))
        if not np.any(kept):
            return
        longest = float(steps[kept].max()) + self.settings.update_min_d
        samples = config.ghost_path_samples
        spacing = longest / max(samples - 1, 1)
        thinnest = max(self.map.resolution, THINNEST_WALL_M)
        if spacing > 1.5 * thinnest:
            needed = int(np.ceil(longest / thinnest)) + 1
            warnings.warn(
                f"odometry: steps of up to {longest:.2f} m between updates put the ghost prior's "
                f"{samples} samples {spacing * 100:.0f} cm apart, over 1.5x a {thinnest * 100:.0f} cm "
                f"wall (a particle may cross it unpenalised); set ghost_path_samples >= {needed}",
                stacklevel=3,
            )

    def run(
        self,
        key: jax.Array,
        state: FilterState,
        frames: FrameInput,
        params: FilterParams | None = None,
        chunk: int | None = None,
        progress: Progress | None = None,
        on_chunk: Callable[[int, FilterState], None] | None = None,
    ) -> tuple[FilterState, StepInfo]:
        """Run the compiled scan over ``frames`` (one key per frame is split from ``key``).

        With ``chunk``, the frames go through in fixed-size chunks (the last padded with
        no-op frames, so one program serves every chunk), ``progress`` advances once
        each is computed and ``on_chunk(frames_done, state)`` sees the state there (e.g. to keep a
        few particle clouds); the answer is identical to a single scan.
        """
        params = params if params is not None else self.params
        num_frames = int(frames.odom_delta.shape[0])
        keys = jax.random.split(key, num_frames)
        if chunk is None or chunk >= num_frames:
            final, infos = self._run(keys, state, frames, self.fields, params)
            if progress is not None:
                jax.block_until_ready(final)
                progress.advance(num_frames)
            return final, infos
        pad = (-num_frames) % chunk
        num_columns = frames.label.shape[1]
        padded = FrameInput(
            jnp.concatenate([frames.odom_delta, jnp.zeros((pad, 3), jnp.float32)]),
            jnp.concatenate([frames.label, jnp.zeros((pad, num_columns), frames.label.dtype)]),
            jnp.concatenate([frames.range, jnp.full((pad, num_columns), jnp.nan, jnp.float32)]),
            jnp.concatenate([frames.force_update, jnp.zeros(pad, bool)]),
        )
        if pad:
            keys = jnp.concatenate([keys, jax.random.split(jax.random.fold_in(key, 1), pad)])
        pieces = []
        for start in range(0, num_frames + pad, chunk):
            part = jax.tree.map(lambda a, s=start: a[s : s + chunk], padded)
            state, infos = self._run(keys[start : start + chunk], state, part, self.fields, params)
            pieces.append(infos)
            if progress is not None or on_chunk is not None:
                # dispatch is asynchronous: without this the bar reaches 100 % at once,
                # and on_chunk would see a state still being computed
                jax.block_until_ready(state)
            if progress is not None:
                progress.advance(min(chunk, num_frames - start))
            if on_chunk is not None:
                on_chunk(min(start + chunk, num_frames), state)
        stacked = jax.tree.map(lambda *xs: jnp.concatenate(xs)[:num_frames], *pieces)
        return state, stacked

    def _check_layout(self, sequence: Any) -> None:
        """The sensor layout is compiled in (bearings) or bound in the params (range_max,
        sensor offset): a sequence of another layout needs its own Localiser."""
        same = (
            np.array_equal(np.asarray(sequence.bearing, np.float32), self.bearing)
            and np.float32(sequence.range_max) == np.float32(self.range_max)
            and np.array_equal(np.asarray(sequence.sensor_offset, np.float32), self.sensor_offset)
        )
        if not same:
            raise InputError(
                "argument",
                "sequence",
                "its bearings, range_max or sensor_offset differ from this Localiser's; "
                "build one for it (Localiser.for_sequence)",
            )

    def initial_state(
        self,
        key: jax.Array,
        init: str,
        init_pose: SequenceABC[float] | None = None,
        groundtruth: np.ndarray | None = None,
    ) -> FilterState:
        """``init="global"`` or ``"room"`` (Gaussian around ``init_pose`` or the first
        ground-truth pose, with the paper's 2 m / 2 rad spread)."""
        if init == "global":
            return self.init_global(key)
        if init == "room":
            if init_pose is None:
                if groundtruth is None:
                    raise InputError(
                        "argument", "init", "room-level init needs --init-pose or a groundtruth.tum"
                    )
                init_pose = groundtruth[0]
            return self.init_pose(key, init_pose)
        raise InputError("argument", "init", f"expected 'global' or 'room', got {init!r}")

    def run_sequence(
        self,
        key: jax.Array,
        sequence: Any,
        init: str = "global",
        init_pose: SequenceABC[float] | None = None,
        params: FilterParams | None = None,
        chunk: int | None = None,
        progress: Progress | None = None,
        on_chunk: Callable[[int, FilterState], None] | None = None,
    ) -> RunResult:
        """Initialise and run on a whole :class:`~sedar_jax.io.sequence.Sequence` of this
        Localiser's sensor layout (bearings, range_max, sensor offset)."""
        self._check_layout(sequence)
        k_init, k_run = jax.random.split(key)
        state = self.initial_state(k_init, init, init_pose, sequence.groundtruth)
        frames = self.frames(sequence.odom, sequence.label, sequence.range)
        if on_chunk is not None:
            on_chunk(0, jax.block_until_ready(state))  # initialisation is dispatched asynchronously
        final, infos = self.run(
            k_run, state, frames, params, chunk=chunk, progress=progress, on_chunk=on_chunk
        )
        info = {name: np.asarray(value) for name, value in infos._asdict().items()}
        poses = info.pop("pose").astype(np.float64)
        cov = info.pop("covariance").astype(np.float64)
        return RunResult(np.asarray(sequence.stamp, np.float64), poses, cov, info, final)
