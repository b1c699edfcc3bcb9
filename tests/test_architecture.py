"""The host/device wall and the torch/jax wall of the design card."""

from __future__ import annotations

import ast
import subprocess
import sys

from conftest import REPO


def _imported_modules(path) -> set[str]:
    tree = ast.parse(path.read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name.split(".")[0] for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module.split(".")[0])
    return names


def test_pf_imports_no_host_libraries() -> None:
    for path in (REPO / "sedar_jax" / "pf").glob("*.py"):
        bad = _imported_modules(path) & {"scipy", "cv2", "torch", "yaml"}
        assert not bad, f"{path.name} imports {bad}"


def test_sedar_jax_never_imports_torch() -> None:
    for path in (REPO / "sedar_jax").rglob("*.py"):
        assert "torch" not in _imported_modules(path), path


def test_importing_sedar_jax_loads_neither_jax_nor_torch() -> None:
    code = (
        "import sys, sedar_jax, sedar_jax.io.maps, sedar_jax.io.sequence, sedar_jax.metrics; "
        "print('jax' in sys.modules, 'torch' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=REPO)
    assert out.stdout.split() == ["False", "False"]
