"""The workflows' report figures (omnirig.figures): what each one writes and returns, its size from its layout,
the contact-sheet strip's panels and labels; and that the workflow modules leave the drawing to it."""

from __future__ import annotations

import base64
import io
from pathlib import Path

import numpy as np
import pytest

from omnirig import figures
from rigsim import load_rig
from rigsim.rigdesign import FrameGeometry, pixel_angle_rad, resolution_vs_distance


def _image(png: bytes) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)))


def _uri_bytes(uri: str) -> bytes:
    prefix = "data:image/png;base64,"
    assert uri.startswith(prefix)
    return base64.b64decode(uri[len(prefix) :])


def _geometry(rng: np.random.Generator, n: int) -> FrameGeometry:
    return FrameGeometry(
        cams_seeing=rng.integers(0, n + 1, (40, 80)),
        surface=rng.random((40, 80)) > 0.2,
        best_angle_deg=rng.uniform(0.1, 40.0, (40, 80)),
        index_per_px=rng.uniform(0.3, 60.0, (40, 80)),
    )


def test_study_figures_write_the_png_they_return(tmp_path):
    """Each study figure is written at its path (folders made) and returned as the data URI of the same bytes,
    at 72 dpi: the geometry row is 15 x 3.1 in whatever the map size, the metric bars grow with the rows."""
    path = tmp_path / "figures" / "geometry_a.png"
    uri = figures.geometry_figure("a", _geometry(np.random.default_rng(0), 4), 4, path)
    assert _uri_bytes(uri) == path.read_bytes()
    assert _image(path.read_bytes()).shape[:2] == (round(3.1 * 72), 15 * 72)

    cfg = load_rig("omnimvs-urban").scaled(0.125)
    curves = {"a": resolution_vs_distance(cfg, (2.0, 10.0, 50.0), pixel_angle_rad(cfg))}
    path = tmp_path / "figures" / "resolution.png"
    assert _uri_bytes(figures.resolution_figure(curves, path)) == path.read_bytes()
    assert _image(path.read_bytes()).shape[:2] == (round(3.6 * 72), 12 * 72)

    rows = [{"scene": "s", "rig": r, "method": "sweep", "MAE": 2.0 + i, ">3": 9.0} for i, r in enumerate("abc")]
    heights = []
    for n in (1, 3):
        path = tmp_path / f"metrics{n}.png"
        assert _uri_bytes(figures.metrics_figure(rows[:n], path)) == path.read_bytes()
        heights.append(_image(path.read_bytes()).shape[0])
    assert heights == [round((0.9 + 0.35 * n) * 72) for n in (1, 3)]


def test_metrics_figure_without_numbers_draws_nothing(tmp_path):
    assert (
        figures.metrics_figure([{"scene": "s", "rig": "a", "method": "omnids", "MAE": None}], tmp_path / "m.png")
        is None
    )
    assert not (tmp_path / "m.png").exists()


def _doc(corruptions: list[str]) -> dict:
    def cell(mae: float) -> dict:
        return {"legacy": {"MAE": mae, ">3": 2 * mae}, "full": {}}

    cells = {
        n: {str(s): {**cell(1.0 + s), "relative_degradation": {"MAE": 0.2 * s}} for s in (1, 2)} for n in corruptions
    }
    return {"corruptions": {n: {} for n in corruptions}, "methods": {"sweep": {"clean": cell(1.0), "cells": cells}}}


@pytest.mark.parametrize(("count", "grid"), [(1, (1, 1)), (5, (1, 5)), (6, (2, 5))])
def test_curves_figure_has_one_panel_per_corruption_five_to_a_row(count, grid):
    """80 dpi, 2.7 in per column and 2.3 in per row (+ 0.3 in for the shared axis label)."""
    doc = _doc([f"c{i}" for i in range(count)])
    rows, cols = grid
    png = figures.curves_figure(doc, "MAE")
    assert _image(png).shape[:2] == (round((2.3 * rows + 0.3) * 80), round(2.7 * cols * 80))
    assert figures.curves_figure(doc, "MAE", relative=True) != png  # the relative curves are other numbers


def test_labelled_strip_puts_the_panels_side_by_side_with_their_labels():
    """Grey and RGB panels resized to the width (the first one's aspect), each labelled at its top left."""
    grey = np.full((100, 200), 255, np.uint8)
    rgb = np.zeros((50, 100, 3), np.uint8)
    rgb[..., 1] = 200
    img = _image(figures.labelled_strip([grey, rgb], ["clean", "severity 1"], width_px=64))
    assert img.shape == (32, 128, 3)
    assert np.all(img[-1, 60] == 255) and np.all(img[-1, 124] == (0, 200, 0))  # the panels, away from the labels
    for x0 in (0, 64):  # the black label box and its white text
        box = img[:10, x0 : x0 + 20]
        assert np.all(box[0, 0] == 0) and box.max() > 200


def test_the_workflow_modules_leave_the_drawing_to_figures():
    root = Path(figures.__file__).parent
    for name in ("study.py", "robustness.py"):
        text = (root / name).read_text()
        assert "matplotlib" not in text and "cv2" not in text, name
