"""Report building blocks: the one colouriser's colour-bar PNGs, omnids predict's previews on one scale."""

import io

import numpy as np
from PIL import Image

from rigsim import ErpGrid, load_rig
from rigsim.colour import InvDepthScale, with_colourbar_png


def _png(data: bytes) -> np.ndarray:
    return np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))


def test_colour_bar_png_keeps_the_image_and_adds_its_scale_below():
    rgb = InvDepthScale(1.0).rgb(np.tile(np.linspace(0, 1, 320, dtype=np.float32), (80, 1)))
    img = _png(with_colourbar_png(rgb, InvDepthScale(1.0), "inverse depth (1/m)"))
    assert img.shape[1] == 320 and img.shape[0] > 80 + 40  # the image at its own width, the bar below it
    assert np.abs(img[:80].astype(int) - rgb.astype(int)).max() <= 2  # the image itself is unchanged


def test_predict_previews_share_a_scale_when_asked(tmp_path):
    from omnids.predict import write_prediction

    index = load_rig("omnimvs-urban").index
    erp = ErpGrid(40, 160, 45.0)
    near = np.full(erp.shape, 150.0, np.float32)
    far = np.full(erp.shape, 20.0, np.float32)
    far[:, :80] = 150.0  # the same value as `near` in the left half
    valid = np.ones(erp.shape, bool)
    top = float(index.index_to_invdepth(np.float32(150.0)))
    for name, top_per_m in (("own", None), ("shared", top)):
        out = tmp_path / name
        out.mkdir()
        write_prediction(out, 1, near, valid, index, erp, top_per_m)
        write_prediction(out, 2, far, valid, index, erp, top_per_m)
    own1, own2 = (
        _png((tmp_path / "own" / "00001.png").read_bytes()),
        _png((tmp_path / "own" / "00002.png").read_bytes()),
    )
    sh1, sh2 = (
        _png((tmp_path / "shared" / "00001.png").read_bytes()),
        _png((tmp_path / "shared" / "00002.png").read_bytes()),
    )
    # one shared top: the same inverse depth has the same colour in both frames
    assert np.array_equal(sh1[10, 20], sh2[10, 20])
    # each frame's own 99th percentile: here frame 2's top is also 150, frame 1's too; the far half differs
    assert not np.array_equal(sh2[10, 20], sh2[10, 140]) and own1.shape == own2.shape == sh1.shape
