"""Shaping XLA CPU's loops: what to compute once, apart, or in chunks.

XLA fuses producers into their consumers. That is usually right, but on CPU three
patterns cost more fused than apart, and the particle filter hits all three:

* an expensive per-particle value (the heading's cos/sin, a random draw) fused into
  per-beam consumers is recomputed for every beam and every use;
* index arithmetic fused into the gather that consumes it runs one element at a time,
  where on its own it is vectorised;
* a particles x beams intermediate that leaves the cache between being written and
  being read.

:func:`computed_apart` handles the first two (a conditional is a fusion boundary XLA
keeps), :func:`in_particle_chunks` the third. Off CPU both are plain calls. (A dot
with the identity used to serve for the first; since jax 0.10 XLA CPU hands it to
YNNPACK, which cost 1.2 ms for three rows of 50k.)
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from jax import Array, custom_batching
from jax.extend import core as jax_core


def on_cpu() -> bool:
    """Whether the default backend (the one jit compiles for) is XLA CPU."""
    return jax.default_backend() == "cpu"


def _closure_convert_all(fn: Callable[..., Any], *args: Array) -> tuple[Callable[..., Any], list[Any]]:
    """``(converted, consts)`` with ``converted(*args, *consts) == fn(*args)``: every value
    ``fn`` closes over hoisted into ``consts``.

    ``jax.closure_convert`` hoists only floating-point tracers. An integer table (the
    first-hit table) or a NumPy constant stays closed over, and a ``custom_vmap``
    function may not close over a batched value: under ``jax.vmap`` a conditional with
    a batched predicate batches all of its operands, constants included (a ``rays``
    sweep with ``ray_doors: learn`` failed so).
    """
    closed, out_shape = jax.make_jaxpr(fn, return_shape=True)(*args)
    out_tree = jax.tree.structure(out_shape)
    num_args = len(jax.tree.leaves(args))

    def converted(*operands: Any) -> Any:
        flat_args = jax.tree.leaves(operands[:num_args])
        jaxpr = jax_core.ClosedJaxpr(closed.jaxpr, list(operands[num_args:]))
        return jax.tree.unflatten(out_tree, jax_core.jaxpr_as_fun(jaxpr)(*flat_args))

    return converted, list(closed.consts)


def computed_apart(fn: Callable[..., Any], *args: Array) -> Any:
    """``fn(*args)`` (an array or a tuple of them), computed into memory before its
    consumers run (on CPU).

    XLA CPU fuses index arithmetic into the gather that consumes it, and that fused
    loop runs one element at a time: the beam endpoints' arithmetic then costs twice
    what it does vectorised on its own. A conditional is a fusion boundary XLA keeps;
    both branches are ``fn``, so the predicate does not matter (it only has to depend
    on data, or XLA folds the conditional away).

    Under ``jax.vmap`` (the batched sweeps) a conditional whose predicate is batched
    becomes a select that runs both branches; a custom batching rule instead vmaps
    ``fn`` inside one conditional with an unbatched predicate, so ``fn`` runs once.
    """
    if not on_cpu():
        return fn(*args)
    # The batching rule needs every input explicit: values ``fn`` closes over (traced
    # fields, params, the scan, constants) become trailing operands.
    converted, closed_over = _closure_convert_all(fn, *args)

    @custom_batching.custom_vmap
    def apart(*operands: Array) -> Any:
        return jax.lax.cond(jnp.ravel(operands[0])[0] != 0, converted, converted, *operands)

    @apart.def_vmap
    def apart_batched(axis_size: int, in_batched: list[bool], *operands: Array) -> tuple[Any, Any]:
        in_axes = [0 if batched else None for batched in in_batched]
        out = computed_apart(jax.vmap(converted, in_axes=in_axes, axis_size=axis_size), *operands)
        return out, jax.tree.map(lambda _: True, out)

    return apart(*args, *closed_over)


#: Beams per particle chunk on CPU: the chunk's endpoint cells (4 bytes each) stay in
#: cache between being computed and being gathered.
CHUNK_BEAMS = 1 << 19


def in_particle_chunks(fn: Callable[..., Any], per_particle: tuple[Array, ...], num_beams: int) -> Any:
    """``fn`` (f32[n] arrays -> an f32[n] array, or a tuple of them) over chunks of about
    ``CHUNK_BEAMS / num_beams`` particles in turn (CPU; one call elsewhere), its
    outputs f32[N] each. The same values as one call: each particle's beams are summed
    in the same order."""
    num = per_particle[0].shape[0]
    num_chunks = -(-num * num_beams // CHUNK_BEAMS)
    if num_chunks <= 1 or not on_cpu():
        return fn(*per_particle)
    size = -(-num // num_chunks)
    padded = tuple(jnp.pad(a, (0, num_chunks * size - num)).reshape(num_chunks, size) for a in per_particle)
    out = jax.lax.map(lambda chunk: fn(*chunk), padded)
    return jax.tree.map(lambda a: a.reshape(-1)[:num], out)
