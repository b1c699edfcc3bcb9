"""Rays through doorways: semantic raycasting when the doors' state is unknown.

The spec draws a doorway as free (or unknown) cells that carry the door label, and a
camera may see a closed door (its leaf or frame: the column says "door") or look
through an open one (the column names what lies beyond). The filter's raycast stops at
door cells, which is right for closed doors and wrong for open ones: a robot in a
building whose doors stand open sees the next room's wall through every doorway, and
every particle looking at the right doorway is penalised for it. A simulated building
with open doors (``bench/reliability.py map-errors --conditions doors_open``) made
``rays`` lose track from a room-level start.

``ray_doors`` (:class:`~sedar_jax.config.Settings`) chooses the model:

* ``"closed"``: rays stop at door cells (the paper's raycast on the label image);
* ``"open"``: a ray that reaches a door cell goes on to the first stopping cell that is
  not a door and is scored there;
* ``"either"``: each ray takes the better of the two explanations, the door closed or
  open (a per-ray latent door state, maximised rather than summed so that a ray that
  meets no door keeps its score and one that meets a door is never penalised for it);
* ``"learn"``: "closed", "open" or "either", chosen online from the scans and door by
  door: the filter counts, per door of the map (a connected run of door cells), the
  rays that meet it and how many of them the scan labels "door" (posterior-weighted,
  slowly forgotten: :func:`learn_door_counts`). A high share means a shut door, a
  share near the mislabel rate an open one, "either" is the undecided band between
  (thresholds at :data:`DOOR_PRIOR_RAYS`). A door's share leans on the building's (all
  doors' counts plus a prior of shut doors, :func:`door_shares`), so a door seen by
  few rays follows the building: all doors shut or all open, as a sequence made by a
  raycaster that stops (or does not stop) at door cells shows, is learnt from every
  door at once, and a building with some doors open is learnt door by door.

The continuation beyond a door is read from a small table (:func:`build_door_table`):
for every door cell and heading bin, the first non-door stopping cell along the ray
from the door cell's centre in the bin's central direction, found by the exact marcher.
It is approximate as the first-hit table is (:mod:`sedar_jax.pf.ray_lut`: origin
rounded to the door cell's centre, heading to the bin's centre) whatever the caster of
the first hit; it costs D x B x 8 bytes for D door cells plus 4 bytes per map cell
(the office at 128 bins: about 2 MB) and a second of building. "learn" reads it only
while the scans say the doors may be open.
"""

from __future__ import annotations

import functools
import hashlib
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from sedar_jax.config import RAY_DOOR_MODELS, FilterParams
from sedar_jax.fields import MapFields, door_components, ray_clearance
from sedar_jax.pf.ray_lut import BUILD_STAGES, bin_centres
from sedar_jax.pf.raycast import cast_rays, heading_bins

#: "learn": the evidence starts as if DOOR_PRIOR_RAYS rays had met a door and a share
#: DOOR_PRIOR_SHARE of them had seen one (doors shut, as the paper's raycast assumes;
#: a few updates of evidence outweigh it). At or above DOOR_SEEN_SHUT the
#: doors count as shut ("closed"), below DOOR_SEEN_OPEN as open ("open"), in between
#: each ray takes the better of the two ("either"). Measured with the simulator (300
#: frames, 12 real floorplans): 0.20-0.67 of all labelled columns say "door" when the
#: doors are shut, 0.006-0.037 (mislabels) when they stand open; on the built-in
#: office the filter's share stayed above 0.28 with the doors shut and fell below 0.05
#: within 40 frames with them open.
DOOR_PRIOR_RAYS = 4.0
DOOR_PRIOR_SHARE = 0.3
DOOR_SEEN_OPEN = 0.1
DOOR_SEEN_SHUT = 0.2
#: A door's own share is pulled towards the building's as if by this many more rays.
#: With 1, on the 12 real floorplans with half of the doors open, 10/12 runs ended
#: within 1 m (one state for the building: 5/12), with every door shut 11/12 as before
#: (docs/RELIABILITY.md section 5, which also has the other strengths tried).
DOOR_POOL_RAYS = 1.0
#: "learn" counts door rays on this many to twice as many particles (a strided subset:
#: after systematic resampling a stratified sample of the posterior). Counting costs a
#: scatter per ray, about 1 ms per 60k rays on 2 cores: on 4096 particles it doubled a
#: 1k-particle step and added 6 ms to a 10k one.
DOOR_COUNT_PARTICLES = 256


class DoorTable(NamedTuple):
    """Where a ray goes on after a door cell (see the module docstring).

    Attributes:
        index: i32[H * W] row of each cell in the tables below (flat image order); -1
            for cells that are not doors.
        beyond: i32[D, B] flat index of the first non-door stopping cell from each door
            cell's centre along each heading bin's central direction; -1 where the ray
            leaves the map first (and everywhere when the map has no door: D = 1).
        reach: f32[D, B] cells from the door cell's centre to where that ray enters
            the cell.
        door_of: i32[D] which door (a connected run of door cells, 0..M-1) each door
            cell belongs to.
        door_cells: i32[M] cells per door; its length M is the number of doors (1,
            with no cell, for a map without doors).
    """

    index: Array
    beyond: Array
    reach: Array
    door_of: Array
    door_cells: Array


def door_stop_masks(fields: MapFields) -> tuple[np.ndarray, np.ndarray]:
    """bool[H, W] door cells and bool[H, W] stopping cells other than doors."""
    stop = np.asarray(fields.ray_dist) < 0
    door = np.asarray(fields.door_dist) == 0
    return door, stop & ~door


def build_door_table(fields: MapFields, num_bins: int = 128) -> tuple[DoorTable, int]:
    """The :class:`DoorTable` of ``fields`` with ``num_bins`` heading bins (numpy
    arrays) and the number of its rays that ran out of steps (stored as misses)."""
    door, stop = door_stop_masks(fields)
    height, width = door.shape
    rows, cols = np.nonzero(door)
    index = np.full(height * width, -1, np.int32)
    index[rows * width + cols] = np.arange(len(rows), dtype=np.int32)
    if len(rows) == 0:
        none = np.zeros(1, np.int32)
        empty = DoorTable(
            index, np.full((1, num_bins), -1, np.int32), np.zeros((1, num_bins), np.float32), none, none
        )
        return empty, 0
    components, num_doors = door_components(door)
    door_of = (components[rows, cols] - 1).astype(np.int32)
    door_cells = np.bincount(door_of, minlength=num_doors).astype(np.int32)
    through = fields._replace(ray_dist=jnp.asarray(ray_clearance(stop)))
    angles = bin_centres(num_bins)
    b = np.tile(np.arange(num_bins), len(rows))
    u0 = np.repeat(cols + 0.5, num_bins).astype(np.float32)
    v0 = np.repeat(height - 1 - rows + 0.5, num_bins).astype(np.float32)
    du = np.cos(angles)[b].astype(np.float32)
    dv = np.sin(angles)[b].astype(np.float32)
    max_cells = jnp.float32(math.hypot(height, width) + 2.0)
    cast = jax.jit(functools.partial(cast_rays, through, max_cells=max_cells, stages=BUILD_STAGES))
    hits = cast(u0, v0, du, dv)
    beyond = np.where(np.asarray(hits.hit), np.asarray(hits.flat_index), -1).astype(np.int32)
    reach = np.asarray(hits.distance, np.float32)
    shape = (len(rows), num_bins)
    table = DoorTable(index, beyond.reshape(shape), reach.reshape(shape), door_of, door_cells)
    return table, int(hits.num_unfinished)


_CACHE: dict[tuple[str, int], DoorTable] = {}
_CACHE_SIZE = 4


def door_table(fields: MapFields, num_bins: int) -> DoorTable:
    """:func:`build_door_table`, kept for the last few maps of this process."""
    door, stop = door_stop_masks(fields)
    digest = hashlib.sha256(door.tobytes() + stop.tobytes() + str(door.shape).encode()).hexdigest()
    key = (digest, num_bins)
    if key not in _CACHE:
        while len(_CACHE) >= _CACHE_SIZE:
            _CACHE.pop(next(iter(_CACHE)))
        _CACHE[key] = build_door_table(fields, num_bins)[0]
    return _CACHE[key]


def attach_door_table(fields: MapFields, num_bins: int) -> MapFields:
    """``fields`` with ``ray_doors`` set (:func:`door_table`)."""
    return fields._replace(ray_doors=DoorTable(*(jnp.asarray(a) for a in door_table(fields, num_bins))))


def door_rows(doors: DoorTable, flat: Array, hit: Array) -> tuple[Array, Array]:
    """(bool: the ray's first hit is a door cell, i32 that cell's row in the tables)
    for rays (any shape) with first hits ``flat`` (i32) and hit flags ``hit``."""
    row = doors.index[flat]
    return hit & (row >= 0), jnp.maximum(row, 0)


def beyond_doors(
    doors: DoorTable, row: Array, angle: Array, distance: Array, max_cells: Array
) -> tuple[Array, Array]:
    """Where rays (any shape) that stopped on a door would stop with the door open.

    Args:
        doors: the map's :class:`DoorTable`.
        row: i32 the first hit's row in the tables (:func:`door_rows`).
        angle: f32 map-frame ray headings (rad).
        distance: f32 cells from the ray's origin to its first hit.
        max_cells: f32[] beyond this total distance a ray is a miss.

    Returns:
        (i32 flat index of the cell beyond, clipped; bool: it is hit within range);
        meaningless for rays whose first hit is not a door.
    """
    num_bins = doors.beyond.shape[-1]
    entry = row * num_bins + heading_bins(angle, num_bins)
    beyond = doors.beyond.reshape(-1)[entry]
    reach = doors.reach.reshape(-1)[entry]
    return jnp.maximum(beyond, 0), (beyond >= 0) & (distance + reach <= max_cells)


def door_count_stride(num_particles: int) -> int:
    """The "learn" model counts door rays on every this-many-th particle (all of them
    up to twice :data:`DOOR_COUNT_PARTICLES`); each stands for ``stride`` particles."""
    return max(1, num_particles // DOOR_COUNT_PARTICLES)


def num_doors(fields: MapFields) -> int:
    """M, the number of doors of ``fields.ray_doors`` (1 without a door table)."""
    return 1 if fields.ray_doors is None else int(fields.ray_doors.door_cells.shape[0])


def initial_door_counts(num: int) -> Array:
    """f32[M, 2] the "learn" model's starting evidence for M doors: none yet (rays that
    saw the door, rays that met it); the building's prior is :func:`door_share`'s."""
    return jnp.zeros((num, 2), jnp.float32)


def door_share(counts: Array) -> Array:
    """f32[] the building's share of rays meeting a door that saw one: every door's
    f32[M, 2] counts plus the prior (:data:`DOOR_PRIOR_RAYS` rays at
    :data:`DOOR_PRIOR_SHARE`)."""
    seen = jnp.sum(counts[:, 0]) + DOOR_PRIOR_SHARE * DOOR_PRIOR_RAYS
    return seen / (jnp.sum(counts[:, 1]) + DOOR_PRIOR_RAYS)


def door_shares(counts: Array) -> Array:
    """f32[M] each door's share of rays meeting it that saw it, its own counts pulled
    towards the building's share (:func:`door_share`) as if by
    :data:`DOOR_POOL_RAYS` more rays: a door seen by a handful of rays follows the
    building, one seen often goes its own way (some doors stand open, others not)."""
    building = door_share(counts)
    return (counts[:, 0] + DOOR_POOL_RAYS * building) / (counts[:, 1] + DOOR_POOL_RAYS)


def shut_share(share: Array, fields: MapFields, params: FilterParams) -> Array:
    """The share of door rays whose door is shut, from the share that saw a door (f32,
    any shape: one per door, say).

    A segmenter names a shut door "door" at its recall r = C[door, door] and what lies
    beyond an open one "door" at its false-alarm rate f (C[door, t] over the other true
    classes t, weighted by their priors on the map), so the share that saw a door is
    r s + f (1 - s) for a shut share s. ``learn``'s thresholds apply to s. With the
    default confusion (the identity: labels taken as true) s is the share itself; with
    a segmenter that recalls half of the doors, a share of 0.15 is s = 0.3, doors shut.
    """
    door = jnp.maximum(fields.door_slot, 0)
    confusion = params.label_confusion
    others = fields.label_present & (jnp.arange(confusion.shape[0]) != door)
    prior = jnp.where(others, fields.label_prior, 0.0)
    recall = confusion[door, door]
    false_alarm = jnp.sum(confusion[door] * prior) / jnp.maximum(jnp.sum(prior), 1e-12)
    shut = (share - false_alarm) / jnp.maximum(recall - false_alarm, 0.05)
    return jnp.where(fields.door_slot >= 0, jnp.clip(shut, 0.0, 1.0), share)


def combine_door_scores(model: str, at_door: Array, closed: Array, opened: Array, door_seen: Array) -> Array:
    """Per-ray scores under the door model (:data:`RAY_DOOR_MODELS`).

    Args:
        model: the ``ray_doors`` setting.
        at_door: bool, the ray's first hit is a door cell.
        closed: f32 score of the first hit; opened: f32 score of the cell beyond the door
            (log p or p^3: the models choose between the two, never mix them).
        door_seen: f32, broadcast against ``closed``: "learn": per ray, the share of
            rays meeting its door whose door is shut (:func:`door_shares`,
            :func:`shut_share`; thresholds at :data:`DOOR_PRIOR_RAYS`).

    Returns:
        f32 scores, the shape of ``closed``.
    """
    if model == "closed":
        return closed
    if model == "open":
        return jnp.where(at_door, opened, closed)
    if model == "either":
        return jnp.where(at_door, jnp.maximum(closed, opened), closed)
    if model == "learn":
        either = jnp.maximum(closed, opened)
        learnt = jnp.where(door_seen < DOOR_SEEN_OPEN, opened, either)
        return jnp.where(at_door & (door_seen < DOOR_SEEN_SHUT), learnt, closed)
    raise ValueError(f"unknown ray_doors {model!r}; valid: {', '.join(RAY_DOOR_MODELS)}")


def learn_door_counts(counts: Array, log_weight: Array, door_codes: Array, rate: Array) -> Array:
    """One update of the "learn" model's evidence, f32[M, 2] per door (rays that saw the
    door, rays that met it); a door's counts are forgotten at ``rate`` per update that
    brings it new evidence, the others keep theirs.

    The scan's counts are weighted by the posterior: sum_i w_i seen_i,d and
    sum_i w_i met_i,d over particles i, on the strided subset the sensor model counted
    (:func:`door_count_stride`; each of its particles stands for ``stride``). Behind a
    shut door a camera sees the door; through an open one it sees what lies beyond,
    and the share falls to the rate of mislabelled columns.

    Args:
        counts: f32[M, 2] the current evidence.
        log_weight: f32[N] normalised log weights after the scan (-inf: inactive).
        door_codes: i32[n, K] for the n = ceil(N / stride) counted particles' labelled
            rays: 2 d + 1 for a ray that met door d and whose column says "door",
            2 d for one that met door d and says something else, -1 for the others
            (:func:`door_codes`).
        rate: f32[] in [0, 1].

    Returns:
        f32[M, 2] the new evidence.
    """
    stride = door_count_stride(log_weight.shape[0])
    weight = jnp.where(jnp.isfinite(log_weight), jnp.exp(log_weight), 0.0)[::stride] * stride
    met = door_codes >= 0
    door = jnp.where(met, door_codes // 2, 0).reshape(-1)
    ray_weight = jnp.where(met, weight[:, None], 0.0)
    saw = jnp.where(door_codes % 2 == 1, ray_weight, 0.0)
    num = counts.shape[0]
    scan = jnp.stack(
        [
            jax.ops.segment_sum(saw.reshape(-1), door, num_segments=num),
            jax.ops.segment_sum(ray_weight.reshape(-1), door, num_segments=num),
        ],
        axis=1,
    )
    return jnp.where(scan[:, 1:] > 1e-6, (1.0 - rate) * counts + scan, counts)


def door_codes(doors: DoorTable, flat: Array, hit: Array, seen_door: Array, labelled: Array) -> Array:
    """i32[n, K] the code of each ray for :func:`learn_door_counts` from first hits
    ``flat`` i32[n, K] and ``hit``, whether each column says "door" (``seen_door``
    bool[K]) and carries a label term (``labelled`` bool[K])."""
    at_door, row = door_rows(doors, flat, hit)
    code = doors.door_of[row] * 2 + seen_door[None, :].astype(jnp.int32)
    return jnp.where(at_door & labelled[None, :], code, -1)
