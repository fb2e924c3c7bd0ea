"""Denoising of rendered radiance with Intel Open Image Denoise (OIDN, through `pyoidn`).

What it gets (`rigsim.render.frame.RigRenderer` with `RenderSettings.denoise = 'oidn'`): for each camera,
the linear radiance times the scene's exposure (`film_gain`), plus two feature buffers of the same render
(Mitsuba's `aov` integrator around the path tracer: same sensor, same samples, same pixel filter):

* albedo: the first hit's diffuse reflectance, [0, 1] per channel (0 for the sky);
* normal: the first hit's shading normal in the rig frame, [-1, 1] (0 for the sky).

OIDN's `RT` filter runs in HDR mode at quality 'high' (fixed: the quality changes the output). The
feature buffers carry the edges: the denoiser smooths along a surface, not across an albedo or normal
discontinuity, so object boundaries stay where the path tracer put them (tested against the GT depth
edges). The result is deterministic for any number of OIDN threads (tested); OIDN picks its kernels by
CPU instruction set, so bytes may differ between CPU generations (as Dr.Jit's LLVM code may).

Pixels the caller marks invalid (beyond a fisheye's max_fov) are given back unchanged.
"""

from __future__ import annotations

import threading

import numpy as np

DENOISERS = ("oidn", "none")
"""Values of `RenderSettings.denoise` / `rigsim render --denoise`."""

AOV_SPEC = "albedo:albedo,nn:sh_normal"
"""Mitsuba `aov` integrator outputs after the nested integrator's RGB: albedo (3 channels), shading normal (3)."""

OIDN_QUALITY = "high"
"""OIDN filter quality (fixed: it changes the output bytes)."""

_LOCK = threading.Lock()
_DEVICES: dict[int, object] = {}


def _device(threads: int):
    """A committed OIDN CPU device with `threads` worker threads (0: OIDN's default), one per count and process."""
    import pyoidn

    with _LOCK:
        dev = _DEVICES.get(threads)
        if dev is None:
            dev = pyoidn.Device(pyoidn.OIDN_DEVICE_TYPE_CPU)
            if threads > 0:
                dev.set_int("numThreads", int(threads))
            dev.set_bool("setAffinity", False)  # a shared machine: do not pin threads to cores
            dev.commit()
            err = dev.get_error()
            if err is not None:
                raise RuntimeError(f"Open Image Denoise: cannot create a CPU device: {err}")
            _DEVICES[threads] = dev
        return dev


def _features(x: np.ndarray, low: float, high: float | None) -> np.ndarray:
    """Contiguous float32 copy with non-finite values set to 0 and clipped to [low, high] (what OIDN expects)."""
    return np.ascontiguousarray(np.clip(np.nan_to_num(x, nan=0.0, posinf=0.0, neginf=0.0), low, high), np.float32)


def oidn_denoise(
    radiance: np.ndarray,
    albedo: np.ndarray,
    normal: np.ndarray,
    invalid: np.ndarray | None = None,
    threads: int = 0,
) -> np.ndarray:
    """Denoised linear radiance (H, W, 3) float32 of one camera image.

    radiance: linear HDR radiance (H, W, 3), exposure applied; albedo (H, W, 3) in [0, 1]; normal
    (H, W, 3) in [-1, 1] (see the module docstring). invalid: (H, W) bool, pixels returned as given.
    threads: OIDN worker threads (0: one per core).
    """
    import pyoidn

    radiance = np.asarray(radiance, np.float32)
    if radiance.ndim != 3 or radiance.shape[2] != 3:
        raise ValueError(f"oidn_denoise: radiance must be (H, W, 3), got {radiance.shape}")
    if albedo.shape != radiance.shape or normal.shape != radiance.shape:
        raise ValueError(f"oidn_denoise: albedo {albedo.shape} and normal {normal.shape} must be {radiance.shape}")
    color = _features(radiance, 0.0, None)
    alb = _features(albedo, 0.0, 1.0)
    nrm = _features(normal, -1.0, 1.0)
    out = np.zeros_like(color)
    dev = _device(int(threads))
    with _LOCK:  # one filter at a time per process (the device is shared)
        flt = pyoidn.Filter(dev, pyoidn.OIDN_FILTER_TYPE_RT)
        try:
            for name, img in (("color", color), ("albedo", alb), ("normal", nrm), ("output", out)):
                flt.set_image(name, img, pyoidn.OIDN_FORMAT_FLOAT3)
            flt.set_bool("hdr", True)
            flt.set_quality(pyoidn.OIDN_QUALITY_HIGH)  # OIDN_QUALITY
            flt.commit()
            flt.execute()
            err = dev.get_error()
        finally:
            flt.release()
    if err is not None:
        raise RuntimeError(f"Open Image Denoise failed: {err}")
    if invalid is not None:
        out[invalid] = radiance[invalid]
    return out


__all__ = ["DENOISERS", "AOV_SPEC", "OIDN_QUALITY", "oidn_denoise"]
