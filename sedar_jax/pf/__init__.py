"""The traced side (jax only): motion, raycasting, sensor models, resampling, filter.

Nothing here imports scipy, opencv or torch; the map arrives as
:class:`sedar_jax.fields.MapFields` built on the host.
"""
