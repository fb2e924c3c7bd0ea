"""The page machinery shared by every HTML page: one environment, one number format, best-value marks and the
sentences computed from the numbers."""

import base64
import io
import math

import numpy as np
from matplotlib.figure import Figure
from PIL import Image

from benchmark.pages import (
    best_cells,
    colourbar_uri,
    figure_png,
    figure_uri,
    fmt_num,
    lower_is_better,
    render_page,
    rgb_uri,
    template_env,
    winner_sentence,
)
from rigsim.colour import ErrorScale


def test_one_environment_per_search_path_with_the_number_filter():
    assert template_env("omnirig") is template_env("omnirig")
    env = template_env()
    assert env.filters["num"](1.23456) == "1.23" and env.from_string("{{ x | num(1) }}").render(x=2.26) == "2.3"
    assert fmt_num(None) == fmt_num(math.nan) == "–" and fmt_num(3) == "3" and fmt_num(np.float32(0.5), 3) == "0.500"


def test_best_value_per_row_follows_the_metric_direction():
    assert lower_is_better("MAE") and lower_is_better(">3") and not lower_is_better("coverage")
    cells = best_cells([3.0, 1.5, None, 1.5])
    assert [c["best"] for c in cells] == [False, True, False, True] and cells[2]["text"] == "–"
    assert [c["best"] for c in best_cells([90.0, 95.0], lower=False)] == [False, True]
    assert not any(c["best"] for c in best_cells([1.0, None]))  # nothing to compare: nothing marked


def test_winner_sentence_is_computed_from_the_numbers():
    rows = {
        "near": {"sweep": 4.0, "omnids": 9.0},
        "edge": {"sweep": 5.0, "omnids": 7.0},
        "far": {"sweep": 20.0, "omnids": 3.0},
        "sky": {"sweep": None, "omnids": 1.0},  # one method only: not counted
    }
    text = winner_sentence(rows, "MAE")
    assert text == "MAE (lower is better): omnids is best on far (1 of 3 labels), sweep on near and edge."
    flipped = {k: {m: (None if v is None else -v) for m, v in by.items()} for k, by in rows.items()}
    assert "sweep is best on far" in winner_sentence(flipped, "MAE")
    assert winner_sentence({"a": {"x": 1.0, "y": 1.0}}, "MAE").endswith("tied on a.")
    per_row = winner_sentence(
        {"MAE": {"x": 1, "y": 2}, "coverage": {"x": 90, "y": 95}}, "On t", "metrics", {"MAE": True, "coverage": False}
    )
    assert per_row == "On t: x is best on MAE (1 of 2 metrics), y on coverage."


def test_pages_share_the_base_layout_and_mark_the_best_values():
    page = render_page(
        "demo.html.j2",
        "omnirig",
        notes=[],
        headline_header=["dataset", "method", "MAE", ""],
        headlines=[
            {
                "name": "t",
                "rows": [{"cells": ["t", "sweep", *best_cells([2.0])], "href": "r"}],
                "conclusion": "On t: x.",
            }
        ],
        scenes=[
            {
                "name": "t",
                "frames": [],
                "regions": [
                    {
                        "name": "thin",
                        "description": "d",
                        "header": ["label", "MAE a", "MAE b"],
                        "rows": [["thin", *best_cells([1.0, 2.0])]],
                        "conclusion": "MAE (lower is better): a is best on thin.",
                    }
                ],
            }
        ],
        lower_is_better="Lower is better.",
    )
    assert page.startswith("<!DOCTYPE html>") and "<style>" in page  # the one base template
    assert '<td class=" best"><b>1.00</b></td>' in page and '<td class="">2.00</td>' in page
    assert page.count("a is best on thin") == 2  # in the findings list and under its table


def test_figure_uri_is_a_png_data_uri():
    from matplotlib.figure import Figure

    fig = Figure(figsize=(1, 1), dpi=20)
    fig.add_subplot(1, 1, 1).plot([0, 1])
    assert figure_uri(fig).startswith("data:image/png;base64,iVBOR")


def _decode(uri: str) -> np.ndarray:
    assert uri.startswith("data:image/png;base64,")
    return np.asarray(Image.open(io.BytesIO(base64.b64decode(uri.split(",", 1)[1]))))


def test_png_helpers_keep_every_pixel_and_savefigs_image():
    rgb = (np.random.default_rng(0).random((40, 160, 3)) * 255).astype(np.uint8)
    assert np.array_equal(_decode(rgb_uri(rgb))[..., :3], rgb)
    assert np.array_equal(_decode(rgb_uri(rgb / 255.0))[..., :3], rgb)  # floats in [0, 1] the same
    fig = Figure(figsize=(2, 1), dpi=50)
    fig.add_subplot(1, 1, 1).plot([0, 1], [1, 0])
    saved = io.BytesIO()
    fig.savefig(saved, format="png")
    drawn = _decode(figure_uri(fig))
    assert drawn.shape[:2] == (50, 100) and np.array_equal(drawn, np.asarray(Image.open(saved)))  # savefig's pixels
    assert np.asarray(Image.open(io.BytesIO(figure_png(fig, dpi=100)))).shape[:2] == (100, 200)
    # one colour bar per scale and label: drawn once, the same data URI every time
    assert colourbar_uri(ErrorScale(10.0), "e") is colourbar_uri(ErrorScale(10.0), "e")
    assert colourbar_uri(ErrorScale(10.0), "e") != colourbar_uri(ErrorScale(5.0), "e")
