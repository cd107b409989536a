"""Plots: non-empty PNGs of the documented pixel size, with drawn content."""

from __future__ import annotations

import struct
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # before anything imports pyplot (no screen here)

import numpy as np
import pytest
from matplotlib.image import imread

from services.recorder.plots import DPI, FORCE_FIGSIZE, GROUP_PANEL_SIZE, plot_force, plot_group


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    assert data[12:16] == b"IHDR"
    w, h = struct.unpack(">II", data[16:24])
    return w, h


def _series(seed: int, n: int = 3000) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 0.02
    f = np.where(t < 5.0, 0.0, 10.0 + 5.0 * np.exp(-(t - 5.0)) + rng.normal(0.0, 0.3, n))
    return t, f


def _distinct_colours(path: Path) -> int:
    img = imread(path)
    rgb = (img[..., :3] * 255).astype(np.uint8).reshape(-1, 3)
    return len(np.unique(rgb, axis=0))


def test_force_png(tmp_path: Path) -> None:
    t, f = _series(1)
    p = plot_force(t, f, 10.0, tmp_path / "sub" / "force.png", "group 2 (a) flat", 40.0)
    assert p.exists() and p.stat().st_size > 10_000
    assert _png_size(p) == (int(FORCE_FIGSIZE[0] * DPI), int(FORCE_FIGSIZE[1] * DPI))
    # Curve, dashed F_d, shaded window and text: many colours, not a blank canvas.
    assert _distinct_colours(p) > 50


def test_force_png_survives_short_and_empty_series(tmp_path: Path) -> None:
    p = plot_force([0.0, 0.1], [0.0, 1.0], 10.0, tmp_path / "short.png", "short", 40.0)
    assert _png_size(p) == (800, 450)
    p = plot_force([], [], 10.0, tmp_path / "empty.png", "empty", 40.0)
    assert _png_size(p) == (800, 450)
    with pytest.raises(ValueError, match="shape"):
        plot_force([0.0, 1.0], [0.0], 10.0, tmp_path / "bad.png", "bad", 40.0)


def test_group_png(tmp_path: Path) -> None:
    cases = [(label, *_series(i)) for i, label in enumerate(("flat", "slope", "curved"))]
    p = plot_group(cases, tmp_path / "group2.png", F_d=10.0, steady_from_s=40.0,
                   title="Group 2: NVTS on three surfaces")
    # 3 cases + the statistics panel in 2 columns -> 2 rows.
    assert _png_size(p) == (int(2 * GROUP_PANEL_SIZE[0] * DPI), int(2 * GROUP_PANEL_SIZE[1] * DPI))
    assert p.stat().st_size > 20_000
    assert _distinct_colours(p) > 50
    one = plot_group(cases[:1], tmp_path / "one.png", F_d=10.0, steady_from_s=40.0, ncols=1)
    assert _png_size(one) == (int(GROUP_PANEL_SIZE[0] * DPI), int(2 * GROUP_PANEL_SIZE[1] * DPI))
    with pytest.raises(ValueError, match="cases"):
        plot_group([], tmp_path / "none.png", F_d=10.0, steady_from_s=40.0)


def test_force_png_with_the_commanded_velocity_panel(tmp_path: Path) -> None:
    from services.recorder.plots import FORCE_VELOCITY_FIGSIZE

    t, f = _series(2)
    v = (t[::3], np.where(t[::3] < 5.0, -0.002, 0.0005 * np.sin(t[::3])))
    p = plot_force(t, f, 10.0, tmp_path / "force.png", "default | built-in nvts | run", 40.0,
                   velocity=v)
    assert _png_size(p) == (int(FORCE_VELOCITY_FIGSIZE[0] * DPI),
                            int(FORCE_VELOCITY_FIGSIZE[1] * DPI))
    assert _distinct_colours(p) > 50
    with pytest.raises(ValueError, match="velocity"):
        plot_force(t, f, 10.0, tmp_path / "bad.png", "bad", 40.0, velocity=([0.0], [0.0, 1.0]))


def test_force_title_names_the_controller() -> None:
    from services.config.scenario import load_scenario
    from services.recorder.outputs import _controller_label

    s = load_scenario("default")
    assert _controller_label(s, None) == "built-in nvts"
    assert _controller_label(s, ".venv/bin/python tests/suite/ref_controller.py --fault skip") \
        == "ref_controller.py --fault skip"
