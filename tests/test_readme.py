"""The README's Python API example runs as written, and its two commands exist."""

from __future__ import annotations

import re

import numpy as np
from conftest import REPO


def test_readme_python_example_runs() -> None:
    text = (REPO / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert blocks, "README has no python example"
    namespace: dict = {}
    exec(compile(blocks[0], "README.md", "exec"), namespace)
    result, result7 = namespace["result"], namespace["result7"]
    assert result.poses.shape == (namespace["seq"].num_frames, 3)
    assert np.all(np.isfinite(result.poses)) and np.all(np.isfinite(result7.poses))
    # the ghost factor was used: a different value gives a different run
    assert not np.array_equal(result.poses, result7.poses)


def test_readme_starts_with_the_two_commands() -> None:
    head = (REPO / "README.md").read_text().splitlines()[:6]
    assert any(line.startswith("make demo") for line in head)
    assert any(line.startswith("make test") for line in head)
    makefile = (REPO / "Makefile").read_text()
    assert "\ndemo:" in makefile and "\ntest:" in makefile
    assert "make test" in (REPO / ".ci" / "run").read_text()
