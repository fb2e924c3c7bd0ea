"""Models from outside: an ONNX file under the suite's I/O contract, run with onnxruntime (docs/model.md,
"Bring your own model (ONNX)").

The contract (`CONTRACT` = 'omnirig-onnx/1'), for a model of one rig at one image size (batch 1, static shapes):

inputs (by name; `images` is required, the other two optional, nothing else allowed)
    images       float32 (1, N_cam, C, H, W), C = 1 (grey, spec 7.2) or 3 (RGB); cameras in config.yaml order;
                 H x W = the dataset's image size times `omnirig.image_scale` (cv2.INTER_AREA resampling of the
                 8-bit image: the grey image, or, when the model has an `intensities` input or reads 'unit'
                 images, the colour image before its conversion to grey, as the suite's data pipeline does).
                 `omnirig.input_norm` 'spec7.3': each camera normalised as spec 7.3 (zero mean, unit population
                 std over its valid pixels, 0 at invalid pixels); 'unit': intensities in [0, 1] (8-bit / 255),
                 0 at invalid pixels.
    invalid      bool (1, N_cam, H, W), True = invalid pixel (mask%d.png or outside the calibrated FOV).
    intensities  float32 (1, N_cam, C', H, W), C' = 1 or 3: intensities in [0, 1], 0 nowhere special (a grey
                 dataset is replicated to 3 channels, an RGB one is averaged for C' = 1).
output (exactly one, any name)
    float32 (1, h, w) on the ERP grid `omnirig.erp_grid` (spec 4.3): `omnirig.output` 'inv_index' = the
    continuous inverse-depth index over `omnirig.num_invdepth` hypotheses down to `omnirig.min_depth_m`
    (spec 6.2; clamped to [0, N - 1] as the reference does), or 'invdepth_per_m' = inverse depth in 1/m
    along the ERP ray from the rig origin. NaN = no estimate.
metadata_props (text values)
    omnirig.contract, omnirig.output, omnirig.erp_grid, omnirig.input_norm (required); omnirig.min_depth_m and
    omnirig.num_invdepth (required for 'inv_index', checked against the dataset whenever given);
    omnirig.image_scale (default 1); omnirig.rig_probe (optional: JSON of probe points in metres and their
    pixels in every camera, checked against the dataset's rig to 0.05 px); omnirig.model (free text).

An ONNX file is untrusted. `load_onnx_model` refuses, with one line naming the file and the key: a file over
`MAX_ONNX_BYTES` (with its external data), external data outside the model's folder (after symlinks), operators
outside the standard ONNX domain (custom operators would need native code), local functions, opsets this
onnxruntime cannot run, a graph `onnx.checker` rejects, and any input, output or metadata the contract does not
allow. The session gets the checked bytes, never the path, so nothing is read twice.
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from omnicore import typed
from omnicore.errors import UnsafePathError, UserError, show
from omnicore.files import confined_path, sha256_bytes
from rigsim import ErpGrid, InverseDepthIndex, Rig

log = logging.getLogger("omnids")

CONTRACT = "omnirig-onnx/1"
META_PREFIX = "omnirig"
MAX_ONNX_BYTES = 2**31 - 1
"""Largest model (the .onnx file plus its external data) accepted: a protobuf message holds at most 2 GiB."""
MIN_OPSET = 13
STANDARD_DOMAINS = ("", "ai.onnx")
INPUT_NAMES = ("images", "invalid", "intensities")
MAX_PROBE_POINTS = 10_000
PROBE_TOLERANCE_PX = 0.05
"""How far (pixels at the model's image size) a probe point may project from the pixel the model recorded."""


class OnnxModelError(UserError, ValueError):
    """An ONNX file that cannot be used under the contract; the message names the file and the key."""


@dataclass(frozen=True)
class OnnxContract:
    """The `omnirig.*` metadata_props of an ONNX model (module doc), typed."""

    contract: str
    output: Literal["inv_index", "invdepth_per_m"]
    erp_grid: str
    input_norm: Literal["spec7.3", "unit"]
    min_depth_m: float | None = None
    num_invdepth: int | None = None
    image_scale: float = 1.0
    rig_probe: str | None = None
    model: str = ""

    def __post_init__(self) -> None:
        if self.contract != CONTRACT:
            raise ValueError(f"config key 'omnirig.contract': expected {CONTRACT!r}, got {show(self.contract)}")
        try:
            ErpGrid.parse(self.erp_grid)
        except ValueError as e:
            raise ValueError(f"config key 'omnirig.erp_grid': {e}") from None
        if self.output == "inv_index" and (self.min_depth_m is None or self.num_invdepth is None):
            raise ValueError(
                "config key 'omnirig.min_depth_m' / 'omnirig.num_invdepth': required when omnirig.output is "
                "'inv_index' (the index range the output is expressed in)"
            )
        if self.min_depth_m is not None and not (math.isfinite(self.min_depth_m) and self.min_depth_m > 0):
            raise ValueError(
                f"config key 'omnirig.min_depth_m': expected a positive distance in m, got {self.min_depth_m}"
            )
        if self.num_invdepth is not None and self.num_invdepth < 2:
            raise ValueError(f"config key 'omnirig.num_invdepth': expected an integer >= 2, got {self.num_invdepth}")
        if not (math.isfinite(self.image_scale) and self.image_scale > 0):
            raise ValueError(f"config key 'omnirig.image_scale': expected a positive factor, got {self.image_scale}")
        if self.rig_probe is not None:
            try:
                doc = json.loads(self.rig_probe)
                ok = (
                    isinstance(doc, dict)
                    and isinstance(doc.get("points_m"), list)
                    and isinstance(doc.get("pixels"), list)
                )
            except ValueError:
                ok = False
            if not ok:
                raise ValueError(
                    "config key 'omnirig.rig_probe': expected the JSON of omnids.onnx_model.rig_probe "
                    '({"points_m": [...], "pixels": [...]})'
                )

    @property
    def grid(self) -> ErpGrid:
        return ErpGrid.parse(self.erp_grid)


def contract_metadata(contract: OnnxContract) -> dict[str, str]:
    """The metadata_props text of a contract (what `parse_contract` reads back)."""
    out = {}
    for key, value in typed.to_plain(contract).items():
        if value is None:
            continue
        out[f"{META_PREFIX}.{key}"] = repr(value) if isinstance(value, float) else str(value)
    return out


def parse_contract(props: dict[str, str], source: str) -> OnnxContract:
    """metadata_props (key -> text) -> OnnxContract; keys outside `omnirig.` are ignored (other tools' notes)."""
    import dataclasses
    import typing

    hints = typing.get_type_hints(OnnxContract)
    fields = {f.name for f in dataclasses.fields(OnnxContract)}
    data: dict[str, Any] = {}
    for key, text in props.items():
        if not key.startswith(META_PREFIX + "."):
            continue
        name = key[len(META_PREFIX) + 1 :]
        data[name] = _number(text, hints[name]) if name in fields else text
    if "contract" not in data:
        raise OnnxModelError(
            f"{source}: key '{META_PREFIX}.contract' missing: not a model exported under the suite's ONNX "
            f"contract (docs/model.md, 'Bring your own model (ONNX)'; expected {CONTRACT!r})"
        )
    return typed.from_mapping(OnnxContract, data, source=source, prefix=META_PREFIX, error=OnnxModelError)


def _number(text: str, tp: Any) -> Any:
    """Metadata text -> int / float where the field is numeric (text that is not a number stays text, and the
    typed builder names the key and what was expected)."""
    import typing

    kinds = set(typing.get_args(tp)) | {tp}
    try:
        if int in kinds:
            return int(text)
        if float in kinds:
            return float(text)
    except ValueError:
        return text
    return text


# --------------------------------------------------------------------------------------------------
# Rig probes: the geometry a model was exported for, checked against a dataset's rig
# --------------------------------------------------------------------------------------------------
def probe_points_m() -> np.ndarray:
    """(P, 3) rig-frame points in metres: the rays of a 5 x 8 ERP grid over +-80 deg at 1, 4 and 30 m."""
    dirs = ErpGrid(5, 8, 80.0).directions().reshape(-1, 3)
    return np.concatenate([dirs * r for r in (1.0, 4.0, 30.0)])


def rig_probe(rig: Rig) -> str:
    """JSON text of the probe points and their pixels (col, row) in every camera of `rig` (null outside the FOV
    or the image): what `omnirig.rig_probe` holds."""
    points = probe_points_m()
    pix, valid = rig.project_all(points)
    cams = []
    for k, cam in enumerate(rig.cameras):
        ok = valid[k] & cam.in_image(pix[k])
        cams.append([[round(float(c), 4), round(float(r), 4)] if v else None for (c, r), v in zip(pix[k], ok)])
    return json.dumps({"points_m": np.round(points, 9).tolist(), "pixels": cams}, separators=(",", ":"))


def check_rig_probe(text: str, rig: Rig, source: str) -> None:
    """Refuse (OnnxModelError naming `source` and the key) a rig whose cameras do not project the probe points
    where the model's rig did."""
    key = f"key '{META_PREFIX}.rig_probe'"
    try:
        doc = json.loads(text)
        points = np.asarray(doc["points_m"], np.float64).reshape(-1, 3)
        recorded = doc["pixels"]
        if len(points) > MAX_PROBE_POINTS:
            raise ValueError(f"at most {MAX_PROBE_POINTS} points")
        if not isinstance(recorded, list) or any(len(c) != len(points) for c in recorded):
            raise ValueError("one pixel list per camera, one entry per point")
    except (ValueError, KeyError, TypeError) as e:
        raise OnnxModelError(f"{source}: {key}: expected the JSON of omnids.onnx_model.rig_probe ({e})") from None
    if len(recorded) != rig.num_cameras:
        raise OnnxModelError(
            f"{source}: {key}: the model was exported for {len(recorded)} cameras, the dataset's rig has "
            f"{rig.num_cameras}"
        )
    pix, valid = rig.project_all(points)
    for k, cam in enumerate(rig.cameras):
        ok = valid[k] & cam.in_image(pix[k])
        for i, entry in enumerate(recorded[k]):
            if (entry is None) != (not ok[i]) or (
                entry is not None
                and float(np.max(np.abs(np.asarray(entry, np.float64) - pix[k][i]))) > PROBE_TOLERANCE_PX
            ):
                raise OnnxModelError(
                    f"{source}: {key}: camera {k} of the dataset's rig projects probe point {i} "
                    f"({show(points[i].tolist())} m) to {show(None if not ok[i] else pix[k][i].round(3).tolist())}, "
                    f"the model's rig to {show(entry)}: the model was exported for another rig (export it with "
                    "`omnids export --data` for this one)"
                )


# --------------------------------------------------------------------------------------------------
# Loading and checking an untrusted file
# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class TensorSpec:
    name: str
    dtype: str
    shape: tuple[int, ...]


@dataclass(frozen=True)
class OnnxModelInfo:
    """A checked ONNX model: its bytes (external data folded in), contract, inputs and output."""

    path: Path
    data: bytes
    sha256: str
    contract: OnnxContract
    inputs: dict[str, TensorSpec]
    output: TensorSpec
    opset: int

    @property
    def num_cameras(self) -> int:
        return self.inputs["images"].shape[1]

    @property
    def channels(self) -> int:
        return self.inputs["images"].shape[2]

    @property
    def image_hw(self) -> tuple[int, int]:
        return tuple(self.inputs["images"].shape[3:5])

    @property
    def grid(self) -> ErpGrid:
        return self.contract.grid

    def describe(self) -> str:
        n, c, (h, w) = self.num_cameras, self.channels, self.image_hw
        extra = [k for k in ("invalid", "intensities") if k in self.inputs]
        return (
            f"input {n} cameras x {c} channel{'s' if c > 1 else ''} x {h} x {w} px (H x W, {self.contract.input_norm}"
            f"{', + ' + ', '.join(extra) if extra else ''}); output {self.contract.output} on ERP "
            f"{self.grid.height}x{self.grid.width}@{self.grid.phi_max_deg:g}"
        )


def _walk_tensors(graph) -> list:
    """Every TensorProto of a graph and its subgraphs that may hold data: initializers, sparse initializers,
    tensor attributes (Constant nodes)."""
    out = list(graph.initializer)
    for sp in graph.sparse_initializer:
        out += [sp.values, sp.indices]
    for node in graph.node:
        for attr in node.attribute:
            if attr.HasField("t"):
                out.append(attr.t)
            out += list(attr.tensors)
            if attr.HasField("g"):
                out += _walk_tensors(attr.g)
            for g in attr.graphs:
                out += _walk_tensors(g)
    return out


def _walk_nodes(graph) -> list:
    out = []
    for node in graph.node:
        out.append(node)
        for attr in node.attribute:
            if attr.HasField("g"):
                out += _walk_nodes(attr.g)
            for g in attr.graphs:
                out += _walk_nodes(g)
    return out


def _fold_external_data(proto, path: Path, budget: int) -> int:
    """Read every external tensor from its file (confined to the model's folder, bounded by `budget` bytes in
    all) into the proto. Returns the bytes read."""
    import onnx

    used = 0
    for tensor in _walk_tensors(proto.graph):
        if tensor.data_location != onnx.TensorProto.EXTERNAL:
            continue
        info = {e.key: e.value for e in tensor.external_data}
        key = f"initializer '{tensor.name}' external_data"
        location = info.get("location", "")
        if not location:
            raise OnnxModelError(f"{path}: {key}: no 'location'")
        try:
            target = confined_path(path.parent, location)
        except UnsafePathError:
            raise OnnxModelError(
                f"{path}: {key}: location {show(location)} resolves outside the model's folder {path.parent} "
                "(through '..', an absolute path or a symlink); external data must lie beside the model"
            ) from None
        if not target.is_file():
            raise OnnxModelError(f"{path}: {key}: location {show(location)}: no such file beside the model")
        try:
            offset = int(info.get("offset", "0"))
            size = target.stat().st_size
            length = int(info["length"]) if "length" in info else size - offset
        except ValueError:
            raise OnnxModelError(f"{path}: {key}: 'offset' / 'length' must be integers") from None
        if offset < 0 or length < 0 or offset + length > size:
            raise OnnxModelError(
                f"{path}: {key}: bytes {offset}..{offset + length} are outside {location} ({size} bytes)"
            )
        used += length
        if used > budget:
            raise OnnxModelError(
                f"{path}: key 'external_data': the model with its external data exceeds {MAX_ONNX_BYTES} bytes"
            )
        with open(target, "rb") as f:
            f.seek(offset)
            tensor.raw_data = f.read(length)
        del tensor.external_data[:]
        tensor.data_location = onnx.TensorProto.DEFAULT
    return used


_DTYPES = {1: "float32", 9: "bool"}


def _spec(path: Path, value, where: str) -> TensorSpec:
    t = value.type
    if not t.HasField("tensor_type"):
        raise OnnxModelError(f"{path}: {where} '{value.name}': expected a tensor")
    tt = t.tensor_type
    dims = []
    for d in tt.shape.dim:
        if not d.HasField("dim_value") or d.dim_value < 1:
            raise OnnxModelError(
                f"{path}: {where} '{value.name}': every dimension must be a fixed size (the contract has static "
                f"shapes, batch 1), got {show(d.dim_param or '?')}"
            )
        dims.append(int(d.dim_value))
    return TensorSpec(value.name, _DTYPES.get(tt.elem_type, f"onnx type {tt.elem_type}"), tuple(dims))


def _check_io(path: Path, proto, contract: OnnxContract) -> tuple[dict[str, TensorSpec], TensorSpec]:
    init_names = {t.name for t in proto.graph.initializer}
    inputs = {v.name: _spec(path, v, "input") for v in proto.graph.input if v.name not in init_names}
    unknown = sorted(set(inputs) - set(INPUT_NAMES))
    if unknown:
        raise OnnxModelError(f"{path}: input {show(unknown[0])}: not in the contract (allowed: {list(INPUT_NAMES)})")
    if "images" not in inputs:
        raise OnnxModelError(f"{path}: input 'images': missing (the contract's required input)")
    img = inputs["images"]
    if img.dtype != "float32" or len(img.shape) != 5 or img.shape[0] != 1 or img.shape[2] not in (1, 3):
        raise OnnxModelError(
            f"{path}: input 'images': expected float32 (1, N_cam, 1 or 3, H, W), got {img.dtype} {img.shape}"
        )
    n, _, h, w = img.shape[1:]
    if "invalid" in inputs and (inputs["invalid"].dtype != "bool" or inputs["invalid"].shape != (1, n, h, w)):
        spec = inputs["invalid"]
        raise OnnxModelError(f"{path}: input 'invalid': expected bool {(1, n, h, w)}, got {spec.dtype} {spec.shape}")
    if "intensities" in inputs:
        spec = inputs["intensities"]
        if spec.dtype != "float32" or len(spec.shape) != 5 or spec.shape[:2] != (1, n) or spec.shape[2] not in (1, 3):
            raise OnnxModelError(
                f"{path}: input 'intensities': expected float32 (1, {n}, 1 or 3, {h}, {w}), got {spec.dtype} {spec.shape}"
            )
        if spec.shape[3:] != (h, w):
            raise OnnxModelError(
                f"{path}: input 'intensities': image size {spec.shape[3:]} differs from images' {(h, w)}"
            )
    if len(proto.graph.output) != 1:
        raise OnnxModelError(f"{path}: outputs: expected exactly one, got {len(proto.graph.output)}")
    out = _spec(path, proto.graph.output[0], "output")
    grid = contract.grid
    if out.dtype != "float32" or out.shape != (1, grid.height, grid.width):
        raise OnnxModelError(
            f"{path}: output '{out.name}': expected float32 (1, {grid.height}, {grid.width}) (key "
            f"'{META_PREFIX}.erp_grid' = {contract.erp_grid!r}), got {out.dtype} {out.shape}"
        )
    return inputs, out


def load_onnx_model(path: str | Path, max_bytes: int = MAX_ONNX_BYTES) -> OnnxModelInfo:
    """Read and check an ONNX file under the contract (module doc); raises OnnxModelError naming the file and
    the key. Nothing in the file is run."""
    path = Path(path)
    if not path.is_file():
        raise OnnxModelError(f"{path}: ONNX model not found" + (" (it is a folder)" if path.is_dir() else ""))
    size = path.stat().st_size
    if size > max_bytes:
        raise OnnxModelError(f"{path}: {size} bytes, more than the {max_bytes} an ONNX model may have here")
    return check_onnx_bytes(path.read_bytes(), path, max_bytes)


def check_onnx_bytes(raw: bytes, path: str | Path, max_bytes: int = MAX_ONNX_BYTES) -> OnnxModelInfo:
    """`load_onnx_model` on bytes already read; `path` names them in messages and its folder is where external
    data may lie."""
    import onnx
    from google.protobuf.message import DecodeError

    path = Path(path)
    if not raw:
        raise OnnxModelError(f"{path}: empty file (0 bytes), not an ONNX model")
    if len(raw) > max_bytes:
        raise OnnxModelError(f"{path}: {len(raw)} bytes, more than the {max_bytes} an ONNX model may have here")
    try:
        proto = onnx.load_model_from_string(raw)
    except (DecodeError, ValueError, RuntimeError) as e:
        raise OnnxModelError(f"{path}: not an ONNX model (protobuf: {show(str(e))})") from None
    if not proto.HasField("graph") or not proto.graph.output:
        raise OnnxModelError(f"{path}: key 'graph': no graph with an output (not an ONNX model?)")
    used = _fold_external_data(proto, path, max_bytes - len(raw))
    domains = {op.domain: op.version for op in proto.opset_import}
    bad = sorted(d for d in domains if d not in STANDARD_DOMAINS)
    if bad:
        raise OnnxModelError(
            f"{path}: key 'opset_import': operator domain {show(bad[0])} is not standard ONNX (custom "
            "operators need native code; the contract allows the ai.onnx domain only)"
        )
    opset = max(domains.get("", 0), domains.get("ai.onnx", 0))
    if not MIN_OPSET <= opset <= onnx.defs.onnx_opset_version():
        raise OnnxModelError(
            f"{path}: key 'opset_import': opset {opset}; expected {MIN_OPSET}..{onnx.defs.onnx_opset_version()}"
        )
    if len(proto.functions):
        raise OnnxModelError(
            f"{path}: key 'functions': {len(proto.functions)} local function(s); the contract allows a plain "
            "graph only (inline them, e.g. onnx.inliner.inline_local_functions)"
        )
    for node in _walk_nodes(proto.graph):
        if node.domain not in STANDARD_DOMAINS:
            raise OnnxModelError(
                f"{path}: node {show(node.name or node.op_type)}: operator {show(node.op_type)} of domain "
                f"{show(node.domain)} is not standard ONNX"
            )
    props = {}
    for p in proto.metadata_props:
        if p.key in props:
            raise OnnxModelError(f"{path}: key {show(p.key)}: given twice in metadata_props")
        props[p.key] = p.value
    contract = parse_contract(props, f"{path}: metadata_props")
    data = proto.SerializeToString() if used else raw
    try:
        onnx.checker.check_model(data)
    except onnx.checker.ValidationError as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else "invalid"
        raise OnnxModelError(f"{path}: key 'graph': onnx.checker: {show(first, 160)}") from None
    inputs, output = _check_io(path, proto, contract)
    return OnnxModelInfo(path, data, sha256_bytes(data), contract, inputs, output, opset)


# --------------------------------------------------------------------------------------------------
# Running it
# --------------------------------------------------------------------------------------------------
def providers_for(device: str) -> list:
    """onnxruntime execution providers for `device`: 'cpu' -> CPU; 'cuda[:N]' -> CUDA (device N) when this
    onnxruntime has the CUDAExecutionProvider, else CPU with a warning."""
    import onnxruntime as ort

    if device.startswith("cuda"):
        if "CUDAExecutionProvider" in ort.get_available_providers():
            dev_id = int(device.split(":", 1)[1]) if ":" in device else 0
            return [("CUDAExecutionProvider", {"device_id": dev_id}), "CPUExecutionProvider"]
        log.warning(
            "--device %s: this onnxruntime has no CUDAExecutionProvider (available: %s; install onnxruntime-gpu): "
            "running on the CPU",
            device,
            ", ".join(ort.get_available_providers()),
        )
    elif device != "cpu":
        raise OnnxModelError(f"--device {device!r}: expected cpu, cuda or cuda:N")
    return ["CPUExecutionProvider"]


def make_session(info: OnnxModelInfo, device: str = "cpu", threads: int | None = None):
    """An onnxruntime InferenceSession on the checked bytes; `threads` intra-op threads (default: torch's
    count, so that the two runtimes compare at the same thread count). Logs the provider that runs it."""
    import onnxruntime as ort
    import torch

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = int(threads or torch.get_num_threads())
    opts.inter_op_num_threads = 1
    opts.log_severity_level = 3
    try:
        sess = ort.InferenceSession(info.data, opts, providers=providers_for(device))
    except Exception as e:  # onnxruntime raises its own exception types for graphs it cannot run
        raise OnnxModelError(f"{info.path}: key 'graph': onnxruntime cannot run it: {show(str(e), 160)}") from None
    log.info(
        "onnxruntime %s runs %s on %s (%d threads)",
        ort.__version__,
        info.path.name,
        sess.get_providers()[0],
        opts.intra_op_num_threads,
    )
    return sess


def check_dataset_fit(info: OnnxModelInfo, rig: Rig, index: InverseDepthIndex) -> None:
    """Refuse (naming the file and the key) a dataset the model was not made for: camera count, image size at
    `omnirig.image_scale`, index range, and the rig probe where the model recorded one. `rig` is the dataset's
    rig already scaled by the contract's image_scale."""
    c = info.contract
    src = f"{info.path}"
    if rig.num_cameras != info.num_cameras:
        raise OnnxModelError(
            f"{src}: input 'images': {info.num_cameras} cameras, the dataset's rig has {rig.num_cameras}"
        )
    sizes = {(cam.height, cam.width) for cam in rig.cameras}
    if sizes != {info.image_hw}:
        raise OnnxModelError(
            f"{src}: input 'images': H x W {info.image_hw}, the dataset's images at key "
            f"'{META_PREFIX}.image_scale' = {c.image_scale:g} are {sorted(sizes)}"
        )
    for key, mine, theirs in (
        ("min_depth_m", c.min_depth_m, index.min_depth_m),
        ("num_invdepth", c.num_invdepth, index.num_invdepth),
    ):
        if mine is not None and not math.isclose(float(mine), float(theirs), rel_tol=1e-9):
            raise OnnxModelError(
                f"{src}: key '{META_PREFIX}.{key}': {mine}, the dataset's index has {theirs} (config.yaml "
                "omnimvs_sweep_min_depth / the hypothesis count): the index units would not agree"
            )
    if c.rig_probe is not None:
        check_rig_probe(c.rig_probe, rig, src)


class OnnxRunner:
    """A checked model with its session: `run(feeds)` -> the raw output (1, h, w) float32, and the conversion
    to the suite's prediction (inverse index over the dataset's hypotheses, validity)."""

    def __init__(self, info: OnnxModelInfo, device: str = "cpu", threads: int | None = None) -> None:
        self.info = info
        self.session = make_session(info, device, threads)
        self.output_name = info.output.name

    def run(self, feeds: dict[str, np.ndarray]) -> np.ndarray:
        try:
            return self.session.run([self.output_name], feeds)[0]
        except Exception as e:  # onnxruntime's own exception types: the graph itself fails on valid inputs
            raise OnnxModelError(
                f"{self.info.path}: key 'graph': onnxruntime failed running it on inputs of the declared shapes: "
                f"{show(str(e), 160)}"
            ) from None

    def to_inv_index(self, out: np.ndarray, index: InverseDepthIndex) -> tuple[np.ndarray, np.ndarray]:
        """(1, h, w) raw output -> (inverse index clamped to [0, N - 1], valid = finite) on the model's grid."""
        x = np.asarray(out[0], np.float64)
        if self.info.contract.output == "invdepth_per_m":
            x = index.invdepth_to_index(x)
        valid = np.isfinite(x)
        idx = np.where(valid, np.clip(x, 0, index.num_invdepth - 1), np.nan).astype(np.float32)
        return idx, valid


def _channels(x: np.ndarray, channels: int) -> np.ndarray:
    """(N, C, H, W) intensities in [0, 1] with C = 1 or 3 -> `channels` channels (grey replicated, RGB averaged
    as spec 7.2: the mean of the 8-bit values, truncated)."""
    if x.shape[1] == channels:
        return x
    if channels == 3:
        return np.repeat(x, 3, axis=1)
    eight_bit = np.rint(x * 255.0)
    return (np.floor(eight_bit.mean(axis=1, keepdims=True)) / 255.0).astype(np.float32)


def onnx_predictor(runner: OnnxRunner, index: InverseDepthIndex):
    """The model as an omnids.predict Predictor: sample -> (inverse index (h, w), valid (h, w)). The sample comes
    from `onnx_frames` (normalised images, masks and, where needed, intensities)."""
    info = runner.info

    def run(sample) -> tuple[np.ndarray, np.ndarray]:
        invalid = sample.invalid.numpy()
        if info.contract.input_norm == "spec7.3":
            images = sample.images.numpy()
        else:
            images = _channels(sample.intensities.numpy(), info.channels) * ~invalid[:, None]
        feeds = {"images": np.ascontiguousarray(images[None], np.float32)}
        if "invalid" in info.inputs:
            feeds["invalid"] = invalid[None]
        if "intensities" in info.inputs:
            feeds["intensities"] = np.ascontiguousarray(
                _channels(sample.intensities.numpy(), info.inputs["intensities"].shape[2])[None], np.float32
            )
        return runner.to_inv_index(runner.run(feeds), index)

    return run


def onnx_frames(info: OnnxModelInfo, data: str, frames) -> Any:
    """The OmniFrames a model under the contract reads: the dataset at `omnirig.image_scale`, on the model's ERP
    grid, RGB when the model takes 3 channels, with intensities when it reads them."""
    from .data import OmniFrames

    return OmniFrames(
        data,
        frames,
        erp=info.grid,
        use_rgb=info.channels == 3,
        require_gt=False,
        image_scale=info.contract.image_scale,
        with_intensities=info.contract.input_norm == "unit" or "intensities" in info.inputs,
        read_gt=False,  # prediction never needs the GT
    )


def onnx_prediction(path: str, data: str, frames, device: str = "cpu"):
    """(frames dataset, predictor, record) of `omnids predict --onnx PATH` (called by omnids.run.run_predict)."""
    info = load_onnx_model(path)
    frames_ds = onnx_frames(info, data, frames)
    check_dataset_fit(info, frames_ds.rig, frames_ds.index)
    runner = OnnxRunner(info, device)
    log.info("%s: %s", info.path, info.describe())
    record = {
        "method": "onnx",
        "onnx": str(info.path),
        "onnx_sha256": info.sha256,
        "contract": typed.to_plain(info.contract) | {"rig_probe": info.contract.rig_probe is not None},
        "providers": runner.session.get_providers(),
    }
    return frames_ds, onnx_predictor(runner, frames_ds.index), record


__all__ = [
    "CONTRACT",
    "MAX_ONNX_BYTES",
    "OnnxContract",
    "OnnxModelError",
    "OnnxModelInfo",
    "OnnxRunner",
    "check_dataset_fit",
    "contract_metadata",
    "load_onnx_model",
    "make_session",
    "onnx_prediction",
    "onnx_predictor",
    "parse_contract",
    "rig_probe",
]
