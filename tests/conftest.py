"""Shared test setup: CPU, persistent compile cache, strict rank promotion."""

from __future__ import annotations

import os
from pathlib import Path

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax

from sedar_jax.api import enable_compilation_cache

enable_compilation_cache(Path(__file__).resolve().parents[1] / ".jax_cache")
jax.config.update("jax_numpy_rank_promotion", "raise")

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
