"""Tests for sedar_jax.plots: each figure is a real PNG, and the floorplan is the right way up."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from sedar_jax.io.maps import FREE, OCCUPIED, UNKNOWN, SemanticMap
from sedar_jax.plots import (
    CLASS_RGB,
    FREE_RGB,
    OCCUPIED_RGB,
    UNKNOWN_RGB,
    draw_floorplan,
    floorplan_rgb,
    map_bounds,
    plot_clouds,
    plot_errors,
    plot_paths,
)

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
CLASSES = {1: "wall", 2: "door", 3: "window", 4: "pillar"}


def tiny_map(origin: tuple[float, float, float] = (-1.0, 2.0, 0.0)) -> SemanticMap:
    """6 x 8 cells of 0.5 m: a walled room, one door cell at row 0, col 1 (top-left)."""
    occupancy = np.full((6, 8), FREE, np.int8)
    labels = np.zeros((6, 8), np.uint8)
    occupancy[[0, -1], :] = OCCUPIED
    occupancy[:, [0, -1]] = OCCUPIED
    labels[occupancy == OCCUPIED] = 1
    occupancy[0, 1], labels[0, 1] = FREE, 2  # the door
    labels[5, 6] = 3  # a window near the bottom-right
    occupancy[3, 3], labels[3, 3] = OCCUPIED, 4
    occupancy[2, 5] = UNKNOWN
    return SemanticMap(occupancy=occupancy, labels=labels, classes=CLASSES, resolution=0.5, origin=origin)


def assert_png(path: Path) -> None:
    data = path.read_bytes()
    assert data.startswith(PNG_MAGIC) and len(data) > 1000
    assert not [p for p in path.parent.iterdir() if p.name.endswith(".tmp")]


def image_index_of_world_point(image, x: float, y: float) -> tuple[int, int]:
    """Which (row, col) of an AxesImage's array a point lands on, read from extent and origin."""
    left, right, bottom, top = image.get_extent()
    rows, cols = image.get_array().shape[:2]
    col = math.floor((x - left) / (right - left) * cols)
    from_bottom = math.floor((y - bottom) / (top - bottom) * rows)
    row = rows - 1 - from_bottom if image.origin == "upper" else from_bottom
    return row, col


def test_floorplan_rgb_colours() -> None:
    semantic_map = tiny_map()
    rgb = floorplan_rgb(semantic_map)
    assert rgb.shape == (6, 8, 3)
    np.testing.assert_allclose(rgb[0, 1], CLASS_RGB["door"])
    np.testing.assert_allclose(rgb[0, 0], CLASS_RGB["wall"])
    np.testing.assert_allclose(rgb[5, 6], CLASS_RGB["window"])
    np.testing.assert_allclose(rgb[1, 1], FREE_RGB)
    np.testing.assert_allclose(rgb[2, 5], UNKNOWN_RGB)
    colours = {
        tuple(np.round(c, 4)) for c in (rgb[0, 1], rgb[0, 0], rgb[5, 6], rgb[3, 3], FREE_RGB, UNKNOWN_RGB)
    }
    assert len(colours) == 6  # every class and state has its own colour
    unlabelled = SemanticMap(
        occupancy=semantic_map.occupancy,
        labels=np.zeros_like(semantic_map.labels),
        classes={},
        resolution=0.5,
    )
    np.testing.assert_allclose(floorplan_rgb(unlabelled)[3, 3], OCCUPIED_RGB)


def test_draw_floorplan_puts_the_door_top_left_in_world_coordinates() -> None:
    from matplotlib.figure import Figure

    semantic_map = tiny_map()
    ax = Figure().add_subplot()
    image = draw_floorplan(ax, semantic_map)
    assert image.get_extent() == pytest.approx([-1.0, 3.0, 2.0, 5.0])
    door_x, door_y = semantic_map.pixel_to_world(0, 1)
    assert (door_x, door_y) == pytest.approx((-0.25, 4.75))  # near the left, at the top
    row, col = image_index_of_world_point(image, door_x, door_y)
    np.testing.assert_allclose(image.get_array()[row, col], CLASS_RGB["door"])
    # and the bottom-right window cell lands on the window colour
    row, col = image_index_of_world_point(image, *semantic_map.pixel_to_world(5, 6))
    np.testing.assert_allclose(image.get_array()[row, col], CLASS_RGB["window"])
    assert ax.get_xlim() == pytest.approx((-1.0, 3.0)) and ax.get_ylim() == pytest.approx((2.0, 5.0))
    labels = [text.get_text() for text in ax.get_legend().get_texts()]
    assert labels == ["free", "occupied", "unknown", "wall", "door", "window", "pillar"]


@pytest.mark.parametrize("yaw", [0.0, math.pi / 2])
def test_rendered_floorplan_matches_world_coordinates(yaw: float) -> None:
    """Render the map and read pixels back: each labelled cell sits at its world position."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    semantic_map = tiny_map(origin=(-1.0, 2.0, yaw))
    xmin, xmax, ymin, ymax = map_bounds(semantic_map)
    scale = 40  # pixels per metre
    fig = Figure(figsize=((xmax - xmin) * scale / 100, (ymax - ymin) * scale / 100), dpi=100)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes((0, 0, 1, 1))
    draw_floorplan(ax, semantic_map, legend=False)
    ax.set_axis_off()
    canvas.draw()
    pixels = np.asarray(canvas.buffer_rgba())[..., :3] / 255.0
    for (row, col), name in (((0, 1), "door"), ((5, 6), "window"), ((0, 0), "wall")):
        x, y = semantic_map.pixel_to_world(row, col)
        px = int((x - xmin) / (xmax - xmin) * pixels.shape[1])
        py = int((ymax - y) / (ymax - ymin) * pixels.shape[0])  # screen row 0 is the top
        np.testing.assert_allclose(pixels[py, px], CLASS_RGB[name], atol=0.02, err_msg=name)


def path_of(semantic_map: SemanticMap, num: int = 30) -> np.ndarray:
    t = np.linspace(0, 1, num)
    return np.column_stack([-0.2 + 2.5 * t, 3.0 + 1.2 * t**2, np.full(num, 0.4)])


def test_plot_paths_writes_a_png(tmp_path: Path) -> None:
    semantic_map = tiny_map()
    gt = path_of(semantic_map)
    estimates = {"range": gt + 0.1, "rays": gt[::-1] - 0.1, "amcl": gt + 0.2}
    out = tmp_path / "figs" / "paths.png"
    plot_paths(out, semantic_map, gt, estimates, {"range": 5, "rays": None}, "paths")
    assert_png(out)
    with pytest.raises(ValueError, match="convergence frame"):
        plot_paths(tmp_path / "bad.png", semantic_map, gt, estimates, {"range": 99}, "paths")
    assert not (tmp_path / "bad.png").exists()


@pytest.mark.parametrize("log_scale", [True, False])
def test_plot_errors_writes_a_png(tmp_path: Path, log_scale: bool) -> None:
    errors = {"range": np.geomspace(5, 0.05, 40), "rays": np.r_[np.full(20, 3.0), np.zeros(20)]}
    errors["rays"][3] = np.nan
    out = tmp_path / "errors.png"
    plot_errors(out, errors, "errors", log_scale=log_scale)
    assert_png(out)


def test_plot_clouds_writes_a_png(tmp_path: Path) -> None:
    semantic_map = tiny_map()
    rng = np.random.default_rng(0)
    truth = np.array([1.0, 3.5, 0.3])
    spread = rng.uniform([-0.5, 2.5, -np.pi], [2.5, 4.5, np.pi], (500, 3)).astype(np.float32)
    tight = (truth + rng.normal(0, 0.1, (500, 3))).astype(np.float32)
    clouds = [
        ("start", spread, np.ones(500, np.float32)),
        ("mid", spread, rng.random(500).astype(np.float32)),
        ("converged", tight, np.zeros(500, np.float32)),  # all-zero weights draw uniformly
    ]
    out = tmp_path / "clouds.png"
    plot_clouds(out, semantic_map, clouds, [truth, truth, truth])
    assert_png(out)
    with pytest.raises(ValueError, match="true poses"):
        plot_clouds(out, semantic_map, clouds, [truth])


def test_failed_save_keeps_the_old_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from matplotlib.figure import Figure

    def half_write(self, handle, **kwargs) -> None:
        handle.write(PNG_MAGIC)
        raise OSError("disk full")

    out = tmp_path / "errors.png"
    out.write_bytes(b"old")
    monkeypatch.setattr(Figure, "savefig", half_write)
    with pytest.raises(OSError, match="disk full"):
        plot_errors(out, {"range": np.ones(5)}, "errors")
    assert out.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["errors.png"]


def test_import_does_not_load_pyplot() -> None:
    import subprocess
    import sys

    code = (
        "import sys, sedar_jax.plots; print('matplotlib.pyplot' in sys.modules, 'matplotlib' in sys.modules)"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.split() == ["False", "False"]
