"""One frame: scene -> radiance of every camera + exact ground truth -> encoded files.

`RigRenderer` is built once per process for a rig and settings (it holds the rig sensor, the
integrator and the cached rays) and renders any number of scenes. `encode_frame` turns a
`FrameResult` into {relative path: bytes}; `rigsim.render.generate` writes those atomically, the
frame record last.
"""

from __future__ import annotations

import json
import platform
import time
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from omnicore.files import json_default, sha256_bytes
from omnicore.typed import deep_merge, from_mapping, to_plain
from scenes import Scene
from scenes.textures import linear_to_srgb

from .. import extras
from ..config import RigConfig
from ..dataset import encode_invdepth_tiff, encode_png
from ..erp import ERP_PRESETS
from ..rig import Rig
from .denoise import AOV_SPEC, DENOISERS, oidn_denoise
from .errors import RenderSettingsError, out_of_range
from .groundtruth import (
    ErpGroundTruth,
    FisheyeGroundTruth,
    GroundTruthSettings,
    RigRays,
    erp_ground_truth,
    fisheye_ground_truth,
)
from .raycast import RayCaster
from .sensor import PixelFilter, RigSensor, make_rig_sensor
from .translate import scene_to_mitsuba


@dataclass(frozen=True)
class RenderSettings:
    """Everything that, with the scene and the seed, determines a frame's bytes.

    Built from a plain mapping by `omnicore.typed.from_mapping` (`render_settings_from_plain`), with
    `to_plain` (= `to_dict`, what config.yaml's `rigsim.render` and every frame record hold) as the inverse.

    spp: samples per pixel, [1, 65536]. max_depth: longest path, [1, 256] (Mitsuba's convention: 1 = direct
    visibility of emitters only, 2 = direct lighting, ...). rr_depth: depth where Russian roulette starts,
    >= 1. pixel_filter: see `sensor.PixelFilter`. blackout_invalid: write 0 beyond each camera's max_fov
    (the OmniMVS data renders the full rectangle, spec 3.7; the mask marks it invalid either way).
    use_analytic: use the scene's exact analytic shapes instead of their meshes.
    denoise: 'oidn' (Open Image Denoise on the linear radiance with albedo and normal features of the same
    render, `rigsim.render.denoise`) or 'none' (the path tracer's radiance as it is).
    gt: the ERP grid and the tolerances of the derived masks.
    """

    spp: int = 16
    max_depth: int = 8
    rr_depth: int = 5
    pixel_filter: PixelFilter = PixelFilter()
    blackout_invalid: bool = False
    use_analytic: bool = True
    denoise: Literal["oidn", "none"] = "oidn"
    gt: GroundTruthSettings = GroundTruthSettings(ERP_PRESETS["full"])

    def __post_init__(self) -> None:
        if not 1 <= self.spp <= 1 << 16:
            raise out_of_range("render settings", "spp", "samples per pixel in [1, 65536]", self.spp)
        if not 1 <= self.max_depth <= 256:
            raise out_of_range("render settings", "max_depth", "a path length in [1, 256]", self.max_depth)
        if self.rr_depth < 1:
            raise out_of_range("render settings", "rr_depth", "a path depth >= 1", self.rr_depth)
        if self.denoise not in DENOISERS:
            raise out_of_range("render settings", "denoise", f"one of {list(DENOISERS)}", self.denoise)

    def to_dict(self) -> dict[str, Any]:
        """The plain mapping (`omnicore.typed.to_plain`) recorded in config.yaml and the frame records."""
        return to_plain(self)


RECORD_ONLY_KEYS = ("variant",)
"""Keys of a recorded `rigsim.render` mapping that are not settings (the Mitsuba variant that rendered)."""


def _legacy_record(data: dict[str, Any]) -> dict[str, Any]:
    """A `rigsim.render` mapping written before the settings were typed (pixel filter as text, the GT
    settings flattened, no denoising) in today's form; today's form is returned as it is."""
    if not isinstance(data.get("pixel_filter"), str):
        return data
    out = {
        k: v for k, v in data.items() if k not in ("gt_erp", "visibility_range_tol", "thin_width_px", "fisheye_maps")
    }
    text = data["pixel_filter"]
    sigma = text[len("gaussian(sigma=") : -len("px)")] if text.startswith("gaussian(sigma=") else None
    out["pixel_filter"] = to_plain(PixelFilter.parse("gaussian:" + sigma if sigma is not None else text))
    out.setdefault("denoise", "none")  # frames of that time were not denoised
    gt = {k: data[k] for k in ("visibility_range_tol", "thin_width_px", "fisheye_maps") if k in data}
    if "gt_erp" in data:
        gt["erp"] = data["gt_erp"]
    if gt:
        out["gt"] = gt
    return out


def render_settings_from_plain(data: Any, source: str = "<render settings>", prefix: str = "") -> RenderSettings:
    """`RenderSettings` from a plain mapping, e.g. a dataset's recorded `rigsim.render` (missing keys take the
    defaults; the recorded 'variant' is ignored; records of older versions are read too). A mapping that does
    not fit raises `RenderSettingsError` naming `source` and the dotted key."""
    if isinstance(data, dict):
        data = _legacy_record({k: v for k, v in data.items() if k not in RECORD_ONLY_KEYS})
        data = deep_merge(to_plain(RenderSettings()), data)  # a partial nested mapping takes the defaults too
    return from_mapping(RenderSettings, data, source=source, prefix=prefix, error=RenderSettingsError)


@dataclass
class FrameResult:
    """Everything one frame produces, in memory."""

    images: list[np.ndarray]  # per camera (H, W, 3) uint8 sRGB
    erp: ErpGroundTruth
    fisheye: FisheyeGroundTruth | None
    scene: Scene
    mitsuba_seed: int
    seconds: dict[str, float] = field(default_factory=dict)


def package_versions() -> dict[str, str]:
    """Versions that can change a frame's bytes (the scene generators depend on numpy, scipy and trimesh; the
    denoiser is pyoidn's Open Image Denoise)."""
    from importlib import metadata

    import drjit
    import mitsuba
    import scipy
    import trimesh

    import rigsim

    try:
        project = metadata.version("omnirig")
    except metadata.PackageNotFoundError:  # running from a source tree that is not installed
        project = rigsim.__version__
    return {
        "omnirig": project,
        "rigsim": rigsim.__version__,
        "mitsuba": mitsuba.__version__,
        "drjit": drjit.__version__,
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "trimesh": trimesh.__version__,
        "pyoidn": metadata.version("pyoidn"),
        "python": platform.python_version(),
    }


MAX_PASS_SPP = 1024


def spp_passes(spp: int, mitsuba_seed: int) -> list[tuple[int, int]]:
    """(samples per pixel, Mitsuba seed) of each render pass: spp split into powers of two (at most
    MAX_PASS_SPP each), largest first; the first pass uses `mitsuba_seed` itself.

    Why: Dr.Jit's LLVM backend runs a kernel in blocks of a power-of-two number of samples, spread over
    threads. A pixel's samples are consecutive, so with a power-of-two spp they never straddle two blocks
    and each pixel is summed by one thread in sample order: bit-identical for any thread count. With
    spp = 7, pixels at block boundaries got their samples from two threads in either order (measured:
    1-ulp differences between 1 and 2 threads).
    """
    sizes = []
    rest = int(spp)
    while rest > 0:
        n = min(1 << (rest.bit_length() - 1), MAX_PASS_SPP)
        sizes.append(n)
        rest -= n
    seeds = [int(mitsuba_seed)]
    for i in range(1, len(sizes)):
        seeds.append(int(np.random.SeedSequence([int(mitsuba_seed), i]).generate_state(1, np.uint32)[0]))
    return list(zip(sizes, seeds))


def radiance_to_srgb8(linear: np.ndarray, film_gain: float) -> np.ndarray:
    """Linear radiance (H, W, 3) times the scene's exposure -> 8-bit sRGB, clipped (no tone curve)."""
    return linear_to_srgb(np.asarray(linear, np.float32) * np.float32(film_gain))


class RigRenderer:
    """Renders scenes with one rig and one `RenderSettings` (create once per process)."""

    def __init__(self, rig: Rig, settings: RenderSettings) -> None:
        from .variant import mitsuba

        self.mi = mitsuba()
        self.rig = rig
        self.settings = settings
        self.rig_sensor: RigSensor = make_rig_sensor(rig, settings.pixel_filter)
        self.integrator = self.mi.load_dict(
            {"type": "path", "max_depth": settings.max_depth, "rr_depth": settings.rr_depth, "hide_emitters": False}
        )
        # The denoiser's feature buffers come from a second `mi.render` per pass with Mitsuba's `aov` integrator
        # alone, same sensor, same spp and seed: the same film samples (its first sampler dimensions are the
        # film position, as the path tracer's), so the buffers are exactly those of an `aov` integrator wrapped
        # around the path tracer (tested), at a fraction of its cost (measured 2.2x the path tracer's time
        # nested, docs/rendering.md); the radiance is the path tracer's alone, as with `denoise: none`.
        self.aov_integrator = (
            self.mi.load_dict({"type": "aov", "aovs": AOV_SPEC}) if settings.denoise == "oidn" else None
        )
        self.rays = RigRays.build(rig, settings.gt.erp, fisheye=settings.gt.fisheye_maps)
        self._invalid_fov = [cam.invalid_mask() for cam in rig.cameras]

    @property
    def variant(self) -> str:
        return self.mi.variant()

    def render_film(self, mscene, mitsuba_seed: int) -> list[np.ndarray]:
        """Float32 (H, W, C) per camera: `mi.render` of the whole rig at once, in one pass per power of two
        of spp (see `spp_passes`), averaged in a fixed order. C = 3 (linear radiance), or 9 with
        denoising: radiance, albedo, shading normal (rig frame)."""
        film = None
        for n, seed in spp_passes(self.settings.spp, mitsuba_seed):
            integrators = [self.integrator] + ([self.aov_integrator] if self.aov_integrator is not None else [])
            part = np.concatenate(
                [
                    np.asarray(
                        self.mi.render(mscene.scene, sensor=self.rig_sensor.sensor, integrator=i, spp=n, seed=seed),
                        dtype=np.float32,
                    )
                    for i in integrators
                ],
                axis=-1,
            )
            weighted = part * np.float32(n / self.settings.spp)
            film = weighted if film is None else film + weighted
        return [np.array(img, dtype=np.float32) for img in self.rig_sensor.crop_all(film)]

    def render_radiance(self, mscene, mitsuba_seed: int) -> list[np.ndarray]:
        """Linear float32 (H, W, 3) radiance per camera, as the path tracer computed it (not denoised)."""
        return [img[..., :3] for img in self.render_film(mscene, mitsuba_seed)]

    def render_images(self, mscene, mitsuba_seed: int) -> list[np.ndarray]:
        """8-bit sRGB (H, W, 3) per camera (`render_film`, then `images_from_film`)."""
        return self.images_from_film(self.render_film(mscene, mitsuba_seed), mscene.film_gain)

    def images_from_film(self, films: list[np.ndarray], film_gain: float) -> list[np.ndarray]:
        """`render_film`'s output -> 8-bit sRGB (H, W, 3) per camera: radiance x film gain, denoised in linear
        radiance when the settings say so (pixels beyond max_fov keep the path tracer's value), sRGB-encoded,
        invalid pixels blacked out with `blackout_invalid`."""
        import drjit as dr

        images = []
        for k, film in enumerate(films):
            if self.settings.denoise == "oidn":
                lin = oidn_denoise(
                    film[..., :3] * np.float32(film_gain),
                    film[..., 3:6],
                    film[..., 6:9],
                    self._invalid_fov[k],
                    dr.thread_count(),
                )
                img = radiance_to_srgb8(lin, 1.0)
            else:
                img = radiance_to_srgb8(film[..., :3], film_gain)
            if self.settings.blackout_invalid:
                img[self._invalid_fov[k]] = 0
            images.append(img)
        return images

    def render(self, scene: Scene, mitsuba_seed: int, radiance: bool = True, ground_truth: bool = True) -> FrameResult:
        """Translate `scene`, render every camera and cast the ground truth."""
        t0 = time.perf_counter()
        mscene = scene_to_mitsuba(scene, self.settings.use_analytic)
        t1 = time.perf_counter()
        images = self.render_images(mscene, mitsuba_seed) if radiance else []
        t2 = time.perf_counter()
        caster = RayCaster(mscene)
        erp = erp_ground_truth(caster, self.rig, self.rays, self.settings.gt) if ground_truth else None
        t3 = time.perf_counter()
        fish = fisheye_ground_truth(caster, self.rays) if (ground_truth and self.settings.gt.fisheye_maps) else None
        t4 = time.perf_counter()
        return FrameResult(
            images,
            erp,
            fish,
            scene,
            int(mitsuba_seed),
            {"translate": t1 - t0, "radiance": t2 - t1, "gt_erp": t3 - t2, "gt_fisheye": t4 - t3},
        )


def encode_frame(result: FrameResult, config: RigConfig, frame: int) -> dict[str, bytes]:
    """{path relative to the dataset root: file bytes} for every file of one frame (record excluded)."""
    files: dict[str, bytes] = {}
    for k, img in enumerate(result.images):
        files[config.img_fmt % (k + 1, frame)] = encode_png(img)
    erp = result.erp
    files[config.gt_depth_fmt % (erp.invdepth.shape[1], frame)] = encode_invdepth_tiff(erp.invdepth)
    files[extras.extra_relpath("instance_erp", frame)] = encode_png(erp.instance)
    files[extras.extra_relpath("semantic_erp", frame)] = encode_png(erp.semantic)
    files[extras.extra_relpath("normal_erp", frame)] = extras.encode_exr(erp.normal)
    files[extras.extra_relpath("visibility_erp", frame)] = encode_png(erp.visibility)
    files[extras.extra_relpath("backface_erp", frame)] = encode_png(erp.backface)
    files[extras.extra_relpath("thin_erp", frame)] = encode_png(erp.thin)
    if result.fisheye is not None:
        for k, (rng, inst) in enumerate(zip(result.fisheye.range_m, result.fisheye.instance)):
            files[extras.extra_relpath("range_cam%d", frame, k)] = extras.encode_exr(rng)
            files[extras.extra_relpath("instance_cam%d", frame, k)] = encode_png(inst)
    return files


def frame_record(
    frame: int, files: dict[str, bytes], result: FrameResult, provenance: dict[str, Any], settings_sha256: str
) -> bytes:
    """The JSON record of a frame (bytes; deterministic: sorted keys, no time stamps, no timings)."""
    scene = result.scene
    rec = {
        "format": extras.FRAME_FORMAT,
        "frame": int(frame),
        "settings_sha256": settings_sha256,
        "scene": {
            "name": scene.name,
            "generator": scene.metadata.get("generator"),
            "params": scene.metadata.get("params"),
            "content_hash": scene.content_hash(),
            "objects": len(scene.objects),
            # what the ids of instance_erp / instance_cam%d mean
            "instances": {
                str(iid): {"name": name, "class": cls, "code": code}
                for iid, (name, cls, code) in sorted(scene.instance_table().items())
            },
        },
        "seed": {"mitsuba": int(result.mitsuba_seed), **provenance.get("seed", {})},
        **{k: v for k, v in provenance.items() if k != "seed"},
        "files": {rel: sha256_bytes(data) for rel, data in sorted(files.items())},
    }
    return (json.dumps(rec, indent=1, sort_keys=True, default=json_default) + "\n").encode()


__all__ = [
    "RenderSettings",
    "RenderSettingsError",
    "render_settings_from_plain",
    "FrameResult",
    "RigRenderer",
    "encode_frame",
    "frame_record",
    "package_versions",
    "radiance_to_srgb8",
    "spp_passes",
]
