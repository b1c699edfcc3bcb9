"""Shared test setup: CPU, persistent compile cache, a private table cache, strict rank
promotion."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

os.environ.setdefault("JAX_PLATFORMS", "cpu")
# First-hit tables go to a fresh directory per test session, never to ~/.cache, so a
# test never reads a table that an older checkout wrote.
os.environ["SEDAR_JAX_TABLE_CACHE"] = tempfile.mkdtemp(prefix="sedar_tables_")

import jax

from sedar_jax.api import enable_compilation_cache

enable_compilation_cache(Path(__file__).resolve().parents[1] / ".jax_cache")
jax.config.update("jax_numpy_rank_promotion", "raise")

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
