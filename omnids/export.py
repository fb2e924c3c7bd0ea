"""`omnids export --format onnx`: an OmniDS checkpoint (the full network or the distilled student) as one ONNX
file under the suite's contract (omnids.onnx_model, docs/model.md "Bring your own model (ONNX)").

The network is built for one rig and one input size per camera, by default the one `omnids predict
--checkpoint` feeds (`omnids.input_size.checkpoint_input`: the checkpoint's training input size): the sweep grids, the ERP rays and the rig projection
of the context fusion are computed from the rig at export time and baked into the graph as constants, the
refinement loop is unrolled for a fixed number of iterations, and the batch is 1. The file records the rig it
was made for (`omnirig.rig_probe`), so `omnids predict --onnx` refuses a dataset of another rig.

Before the file is written, the export is checked: the bytes pass the same checks as any foreign model
(`check_onnx_bytes`), and onnxruntime and PyTorch run one seeded random input; their largest difference (in
inverse-index units) is reported, and above `PARITY_TOLERANCE_INDEX` nothing is written.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import logging
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import Tensor, nn

from omnicore.errors import UserError
from omnicore.files import atomic_write_bytes, sha256_file
from rigsim import RigConfig

from .checkpoint import load_checkpoint
from .config import config_from_dict
from .factory import scaled_rig_config
from .input_size import InputSize, checkpoint_input, requested_input_size
from .models.network import OmniDS
from .onnx_model import (
    CONTRACT,
    MAX_ONNX_BYTES,
    OnnxContract,
    OnnxModelInfo,
    OnnxRunner,
    check_onnx_bytes,
    contract_metadata,
    rig_probe,
)

log = logging.getLogger("omnids")

DEFAULT_OPSET = 18
"""ONNX opset of the export (GridSample needs >= 16; 18 is the torch exporter's default)."""
PARITY_TOLERANCE_INDEX = 1e-3
"""Largest |onnxruntime - PyTorch| (inverse-index units) an export may show on its check input."""


class ExportError(UserError, ValueError):
    """An export that cannot be done as asked (bad option, output in the way, model too large)."""


class ExportParityError(RuntimeError):
    """onnxruntime and PyTorch disagree on the exported graph: a bug of the exporter or of this module."""


class ContractModule(nn.Module):
    """OmniDS behind the contract's inputs: images (1, N, C, H, W) spec-7.3 normalised, invalid (1, N, H, W)
    bool and, for a DINO stream that reads them, intensities (1, N, 3, H, W) in [0, 1] -> the final inverse
    index (1, h, w), clamped to [0, N_hyp - 1] (OmniDS.predict)."""

    def __init__(self, model: OmniDS, iters: int) -> None:
        super().__init__()
        self.model = model
        self.iters = int(iters)

    def forward(self, images: Tensor, invalid: Tensor, intensities: Tensor | None = None) -> Tensor:
        pred = self.model(images, invalid, iters=self.iters, all_iterations=False, dino_images=intensities)[-1]
        return pred.clamp(0, self.model.index.num_invdepth - 1)


def _torch_export(module: nn.Module, inputs: tuple[Tensor, ...], names: list[str], opset: int):
    """torch.onnx.export (the torch.export-based exporter: the TorchScript one cannot export the channels-last
    3-D volumes) -> ONNXProgram, quietly."""
    with warnings.catch_warnings(), torch.no_grad(), contextlib.redirect_stdout(io.StringIO()):
        warnings.simplefilter("ignore")
        return torch.onnx.export(
            module,
            inputs,
            dynamo=True,
            input_names=names,
            output_names=["inv_index"],
            opset_version=int(opset),
            verbose=False,
        )


@dataclass(frozen=True)
class ExportSummary:
    out: Path | None
    bytes: int
    seconds: float
    description: str
    parity_max_abs_index: float
    providers: list[str]
    input_size: InputSize | None = None
    """Pixels per camera the network is built for, and why (`export_onnx`; None from `export_model` alone)."""
    input_size_from: str = ""


@dataclass(frozen=True)
class ExportedModel:
    """An export in memory: the checked ONNX bytes, the contract module they came from and its example inputs
    (in the contract's input order, `names`)."""

    data: bytes
    info: OnnxModelInfo
    module: ContractModule
    inputs: tuple[Tensor, ...]
    names: list[str]
    summary: ExportSummary

    def feeds(self) -> dict[str, np.ndarray]:
        return {k: v.numpy() for k, v in zip(self.names, self.inputs)}


def example_inputs(model: OmniDS, rig_config: RigConfig, reads_intensities: bool, seed: int) -> tuple[Tensor, ...]:
    """Seeded inputs of the model's shapes: random normalised images, the calibration's invalid masks and, if
    read, random intensities (the values only matter for the parity check)."""
    gen = torch.Generator().manual_seed(int(seed))
    h, w = model.image_hw
    n, c = model.num_cameras, model.in_channels
    images = torch.randn(1, n, c, h, w, generator=gen)
    invalid = torch.from_numpy(np.stack([e.camera.invalid_mask() for e in rig_config.cameras]))[None]
    images = images * ~invalid[:, :, None]
    if not reads_intensities:
        return images, invalid
    return images, invalid, torch.rand(1, n, 3, h, w, generator=gen)


def export_model(
    model: OmniDS,
    rig_config: RigConfig,
    iters: int | None = None,
    opset: int = DEFAULT_OPSET,
    seed: int = 0,
    source: str = "",
    name: str | Path = "model.onnx",
) -> ExportedModel:
    """Export a built model for `rig_config` (unscaled; the model's input.image_scale applies) to checked ONNX
    bytes under the contract, and compare onnxruntime with PyTorch on the seeded example input. `source` says
    where the weights came from (recorded in `omnirig.model`); `name` names the bytes in messages."""
    if iters is not None and iters < 1:
        raise ExportError(f"--iters {iters}: expected an integer >= 1")
    if opset < 16:
        raise ExportError(f"--opset {opset}: expected >= 16 (the sweep needs GridSample)")
    model.eval()
    cfg = config_from_dict(model.config, f"{source or 'model'}: field 'config'")
    m = cfg.model
    # the suite's pipeline reads intensities wherever the config has an ImageNet-normalised DINO stream, for the
    # student too (which ignores them): the input stays, so that `images` is made the same way (contract doc)
    reads_intensities = m.dino_reads_intensities
    n_iters = int(iters or m.update.iters)
    rc = scaled_rig_config(m, rig_config)
    inputs = example_inputs(model, rc, reads_intensities, seed)
    names = ["images", "invalid"] + (["intensities"] if reads_intensities else [])
    wrapped = ContractModule(model, n_iters).eval()
    h, w = model.image_hw
    description = (
        f"input {model.num_cameras} cameras x {model.in_channels} channel(s) x {h} x {w} px (H x W, spec-7.3 "
        f"normalised; image_scale {m.input.image_scale:g} of the rig's images)"
        f"{', + intensities' if reads_intensities else ''}; output inv_index on ERP {m.erp.grid}, {n_iters} iterations"
    )
    log.info("exporting %s: %s", source or "the model", description)
    t0 = time.perf_counter()
    quiet = [logging.getLogger(n) for n in ("onnx_ir", "onnxscript", "torch.onnx")]
    levels = [q.level for q in quiet]
    for q in quiet:  # the exporter's passes log every rewrite at INFO
        q.setLevel(logging.WARNING)
    try:
        program = _torch_export(wrapped, inputs, names, opset)
    finally:
        for q, level in zip(quiet, levels):
            q.setLevel(level)
    proto = program.model_proto
    contract = OnnxContract(
        contract=CONTRACT,
        output="inv_index",
        erp_grid=f"{model.output_erp.height}x{model.output_erp.width}@{model.output_erp.phi_max_deg!r}",
        input_norm="spec7.3",
        min_depth_m=float(model.index.min_depth_m),
        num_invdepth=int(model.index.num_invdepth),
        image_scale=float(m.input.image_scale),
        rig_probe=rig_probe(rc.rig),
        model=f"OmniDS ({model.provenance.get('encoder', '?')}), preset {cfg.preset}, {n_iters} iterations"
        + (f", from {source}" if source else ""),
    )
    del proto.metadata_props[:]
    for key, value in contract_metadata(contract).items():
        entry = proto.metadata_props.add()
        entry.key, entry.value = key, value
    if proto.ByteSize() > MAX_ONNX_BYTES:
        raise ExportError(f"{source}: the exported graph has {proto.ByteSize()} bytes, more than one ONNX file holds")
    data = proto.SerializeToString()
    seconds = time.perf_counter() - t0
    info = check_onnx_bytes(data, name)
    runner = OnnxRunner(info)
    with torch.no_grad():
        ref = wrapped(*inputs).numpy()
    got = runner.run({k: v.numpy() for k, v in zip(names, inputs)})
    diff = float(np.max(np.abs(got.astype(np.float64) - ref)))
    if not diff <= PARITY_TOLERANCE_INDEX:
        raise ExportParityError(
            f"onnxruntime and PyTorch differ by {diff:.3g} index units on the check input (tolerance "
            f"{PARITY_TOLERANCE_INDEX}); {name} not written"
        )
    summary = ExportSummary(None, len(data), seconds, description, diff, runner.session.get_providers())
    return ExportedModel(data, info, wrapped, inputs, names, summary)


def export_onnx(
    checkpoint: str | Path,
    rig_config: RigConfig,
    out: str | Path,
    iters: int | None = None,
    image_scale: float | None = None,
    opset: int = DEFAULT_OPSET,
    seed: int = 0,
    force: bool = False,
    input_size: str | InputSize | None = None,
) -> ExportSummary:
    """Export `checkpoint` for `rig_config` (the dataset's or a preset's rig, unscaled) to `out` (module doc).

    The network's input size per camera is `input_size` ('96x100' or an InputSize; `image_scale` is its older
    relative form) or, by default, the one `omnids predict --checkpoint` uses: the checkpoint's training input
    size (`omnids.input_size.checkpoint_input`). It is in the summary (`input_size`, `input_size_from`)."""
    out = Path(out)
    if out.is_dir():
        raise ExportError(f"--out {out}: is a folder; give the path of the .onnx file to write")
    if out.exists() and not force:
        raise ExportError(f"--out {out}: exists; pass --force to replace it")
    if not out.parent.is_dir():
        raise ExportError(f"--out {out}: folder {out.parent} does not exist")
    if iters is not None and iters < 1:
        raise ExportError(f"--iters {iters}: expected an integer >= 1")
    if opset < 16:
        raise ExportError(f"--opset {opset}: expected >= 16 (the sweep needs GridSample)")
    if image_scale is not None and input_size is not None:
        raise ExportError("--image-scale is the older relative form of --input-size; give one of them")
    # the input size `omnids predict --checkpoint` would feed (omnids.input_size): the same function decides both
    chosen = checkpoint_input(checkpoint, rig_config, requested_input_size(rig_config, input_size, image_scale))
    model, _ = load_checkpoint(checkpoint, rig_config, image_scale=chosen.image_scale)
    source = f"{Path(checkpoint).name} sha256 {sha256_file(checkpoint)}"
    exported = export_model(model, rig_config, iters, opset, seed, source, out)
    atomic_write_bytes(out, exported.data)
    return dataclasses.replace(exported.summary, out=out, input_size=chosen.size, input_size_from=chosen.reason)
