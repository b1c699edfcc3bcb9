"""sedar-jax: SeDAR semantic floorplan localisation (Mendez et al., ICRA 2018) in JAX.

Importing the package is cheap and loads neither jax nor torch: the host-side IO
(:mod:`sedar_jax.io`) is numpy/opencv only, so the torch segmentation stage can use it.
The filter lives in :mod:`sedar_jax.pf` and the high-level API in :mod:`sedar_jax.api`.
"""

__version__ = "0.1.0"

from sedar_jax.errors import InputError

__all__ = ["InputError", "__version__"]
