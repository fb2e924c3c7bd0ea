"""Mitsuba variant selection: the one place that decides, and the one place that imports Mitsuba.

Order of preference (issue 4): ``cuda_ad_rgb`` when a GPU is usable, else ``llvm_ad_rgb``, else
``scalar_rgb`` with a warning. "Usable" is decided by *probing*: a short child process imports Dr.Jit,
reports its backends and renders a 16 x 16 Cornell box at 1 spp in the candidate variant. A child is
needed because a bad LLVM does not raise: Dr.Jit 1.5 with the system LLVM 14/15 aborts the whole
process in LLVM's instruction selection ("LLVM ERROR: Cannot select: ... fminimum"). A child is also
the only way to try another ``libLLVM``: Dr.Jit loads LLVM once, when it is first imported.

If the library Dr.Jit finds by itself fails, every ``libLLVM*.so*`` on the usual system paths is
tried, newest version first, and the first that renders is exported as ``DRJIT_LIBLLVM_PATH``.

The decision is exported to the environment (``RIGSIM_MI_VARIANT_INHERITED``, ``DRJIT_LIBLLVM_PATH``), so
the worker processes of ``rigsim render --jobs N`` (spawned, since Dr.Jit is not fork-safe) inherit it
without probing again. Setting ``RIGSIM_MI_VARIANT`` yourself forces a variant (no probing); ``RIGSIM_LLVM_SEARCH`` replaces
the library search paths (colon-separated globs).
"""

from __future__ import annotations

import glob
import json
import os
import re
import subprocess
import sys
import warnings
from dataclasses import dataclass, field
from typing import Any

from omnicore.errors import UserError

VARIANT_ENV = "RIGSIM_MI_VARIANT"
"""Set by the user to force a variant."""
INHERITED_ENV = "RIGSIM_MI_VARIANT_INHERITED"
"""Set by `mitsuba()` for child processes: the parent's decision, reused without probing."""
LLVM_ENV = "DRJIT_LIBLLVM_PATH"
LLVM_SEARCH_ENV = "RIGSIM_LLVM_SEARCH"
"""Colon-separated glob patterns replacing LLVM_SEARCH_GLOBS (empty: search nowhere)."""
PREFERENCE = ("cuda_ad_rgb", "llvm_ad_rgb", "scalar_rgb")
LLVM_SEARCH_GLOBS = (
    "/usr/lib/x86_64-linux-gnu/libLLVM*.so*",
    "/usr/lib/aarch64-linux-gnu/libLLVM*.so*",
    "/usr/lib/llvm-*/lib/libLLVM*.so*",
    "/usr/lib64/libLLVM*.so*",
    "/usr/local/lib/libLLVM*.so*",
    "/opt/homebrew/opt/llvm/lib/libLLVM*.dylib",
)
PROBE_TIMEOUT_S = 120.0


class VariantError(UserError, RuntimeError):
    """Mitsuba cannot be used in the requested variant (or at all)."""


class ScalarFallbackWarning(RuntimeWarning):
    """Neither CUDA nor LLVM works: rendering runs in Mitsuba's scalar variant, one ray at a time."""


# The probe runs in a child process. It prints one JSON line of facts *before* rendering, so that a
# crash during the render (an abort, not an exception) still leaves the facts behind.
_PROBE_CODE = r"""
import json, sys
variant = sys.argv[1]
import drjit as dr
info = {"drjit": dr.__version__, "llvm": bool(dr.has_backend(dr.JitBackend.LLVM)),
        "cuda": bool(dr.has_backend(dr.JitBackend.CUDA))}
try:
    info["llvm_version"] = ".".join(str(v) for v in dr.detail.llvm_version()) if info["llvm"] else None
except Exception:
    info["llvm_version"] = None
import mitsuba as mi
info["mitsuba"] = mi.__version__
info["variants"] = list(mi.variants())
print("RIGSIM_PROBE_INFO " + json.dumps(info), flush=True)
if variant not in mi.variants():
    print("RIGSIM_PROBE_FAIL variant not compiled into this Mitsuba build", flush=True)
    sys.exit(3)
if variant.startswith("cuda") and not info["cuda"]:
    print("RIGSIM_PROBE_FAIL Dr.Jit has no CUDA backend (no NVIDIA driver or GPU)", flush=True)
    sys.exit(3)
if variant.startswith("llvm") and not info["llvm"]:
    print("RIGSIM_PROBE_FAIL Dr.Jit has no LLVM backend (libLLVM not found)", flush=True)
    sys.exit(3)
mi.set_variant(variant)
scene_dict = mi.cornell_box()
scene_dict["sensor"]["film"]["width"] = 16
scene_dict["sensor"]["film"]["height"] = 16
import numpy as np
image = np.asarray(mi.render(mi.load_dict(scene_dict), spp=1))
if not np.all(np.isfinite(image)) or not image.mean() > 0:
    print("RIGSIM_PROBE_FAIL the test render is black or not finite", flush=True)
    sys.exit(4)
print("RIGSIM_PROBE_OK " + json.dumps({"mean": float(image.mean())}), flush=True)
"""


@dataclass
class ProbeResult:
    """One child-process trial of a variant (with one libLLVM for the LLVM variants)."""

    variant: str
    llvm_path: str | None
    ok: bool
    message: str
    info: dict[str, Any] = field(default_factory=dict)


@dataclass
class VariantChoice:
    """The chosen Mitsuba variant and why.

    Attributes:
        variant: e.g. 'llvm_ad_rgb'.
        reason: one sentence a user can read.
        llvm_path: the libLLVM exported as DRJIT_LIBLLVM_PATH (None: Dr.Jit's own search).
        probes: every trial made, in order.
        forced: True when RIGSIM_MI_VARIANT (or the `force` argument) decided.
    """

    variant: str
    reason: str
    llvm_path: str | None = None
    probes: list[ProbeResult] = field(default_factory=list)
    forced: bool = False

    @property
    def is_scalar(self) -> bool:
        return self.variant.startswith("scalar")

    def to_dict(self) -> dict[str, Any]:
        return {"variant": self.variant, "reason": self.reason, "llvm_path": self.llvm_path, "forced": self.forced}


def _llvm_version_key(path: str) -> tuple[int, ...]:
    """Sort key: the version numbers in a libLLVM file name ('libLLVM.so.19.1' -> (19, 1))."""
    nums = re.findall(r"\d+", os.path.basename(path))
    return tuple(int(n) for n in nums) or (0,)


def system_llvm_libraries() -> list[str]:
    """libLLVM shared libraries on the usual system paths (or RIGSIM_LLVM_SEARCH's globs), newest version
    first, each real file once."""
    seen: dict[str, str] = {}
    env = os.environ.get(LLVM_SEARCH_ENV)
    patterns = LLVM_SEARCH_GLOBS if env is None else tuple(p for p in env.split(os.pathsep) if p)
    for pattern in patterns:
        for path in glob.glob(pattern):
            real = os.path.realpath(path)
            if os.path.isfile(real) and real not in seen:
                seen[real] = path
    return sorted(seen.values(), key=_llvm_version_key, reverse=True)


def probe_variant(variant: str, llvm_path: str | None = None, timeout_s: float = PROBE_TIMEOUT_S) -> ProbeResult:
    """Try `variant` in a child process (with DRJIT_LIBLLVM_PATH=`llvm_path` if given)."""
    env = dict(os.environ)
    env.pop(VARIANT_ENV, None)
    env.pop(INHERITED_ENV, None)
    if llvm_path is not None:
        env[LLVM_ENV] = llvm_path
    try:
        proc = subprocess.run(
            [sys.executable, "-c", _PROBE_CODE, variant], capture_output=True, text=True, env=env, timeout=timeout_s
        )
    except subprocess.TimeoutExpired:
        return ProbeResult(variant, llvm_path, False, f"probe timed out after {timeout_s:.0f} s")
    info: dict[str, Any] = {}
    ok, message = False, ""
    for line in proc.stdout.splitlines():
        if line.startswith("RIGSIM_PROBE_INFO "):
            info = json.loads(line.split(" ", 1)[1])
        elif line.startswith("RIGSIM_PROBE_OK"):
            ok = proc.returncode == 0
        elif line.startswith("RIGSIM_PROBE_FAIL "):
            message = line.split(" ", 1)[1]
    if not ok and not message:
        # An abort inside LLVM prints "LLVM ERROR: ..." on stderr; keep its first line as the cause.
        err_lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
        llvm_err = [ln for ln in err_lines if "LLVM ERROR" in ln]
        detail = (llvm_err or err_lines[-1:] or ["no output"])[0].strip()
        message = f"child exited with status {proc.returncode}: {detail[:200]}"
    if ok:
        message = "renders"
    return ProbeResult(variant, llvm_path, ok, message, info)


def choose_variant(
    force: str | None = None, try_cuda: bool = True, llvm_candidates: list[str] | None = None, use_env: bool = True
) -> VariantChoice:
    """Decide the variant (see the module docstring). Does not import Mitsuba in this process.

    force: a variant name that skips probing.
    try_cuda: probe cuda_ad_rgb first.
    llvm_candidates: libLLVM paths to try after Dr.Jit's own choice (default: `system_llvm_libraries()`).
    use_env: honour RIGSIM_MI_VARIANT (the user's choice) and RIGSIM_MI_VARIANT_INHERITED (a parent's).
    """
    forced = force or (os.environ.get(VARIANT_ENV) if use_env else None)
    if forced:
        if forced not in PREFERENCE and not forced.endswith(("_rgb", "_mono", "_spectral")):
            raise VariantError(f"{VARIANT_ENV}={forced!r} is not a Mitsuba variant name (e.g. {', '.join(PREFERENCE)})")
        return VariantChoice(
            forced,
            f"forced by {VARIANT_ENV}" if not force else "forced by the caller",
            llvm_path=os.environ.get(LLVM_ENV),
            forced=True,
        )
    inherited = os.environ.get(INHERITED_ENV) if use_env else None
    if inherited:
        return VariantChoice(inherited, "chosen by the parent process", llvm_path=os.environ.get(LLVM_ENV))
    probes: list[ProbeResult] = []
    if try_cuda:
        p = probe_variant("cuda_ad_rgb")
        probes.append(p)
        if p.ok:
            return VariantChoice("cuda_ad_rgb", "a CUDA GPU is usable", os.environ.get(LLVM_ENV), probes)
    first = probe_variant("llvm_ad_rgb", os.environ.get(LLVM_ENV))
    probes.append(first)
    if first.ok:
        version = first.info.get("llvm_version")
        return VariantChoice("llvm_ad_rgb", f"no usable GPU; LLVM {version} works", os.environ.get(LLVM_ENV), probes)
    tried = {os.path.realpath(first.llvm_path)} if first.llvm_path else set()
    for path in system_llvm_libraries() if llvm_candidates is None else llvm_candidates:
        if os.path.realpath(path) in tried:
            continue
        tried.add(os.path.realpath(path))
        p = probe_variant("llvm_ad_rgb", path)
        probes.append(p)
        if p.ok:
            return VariantChoice(
                "llvm_ad_rgb",
                f"no usable GPU; Dr.Jit's default LLVM failed ({first.message}); {path} works",
                path,
                probes,
            )
    why = "; ".join(f"{p.variant}{' with ' + p.llvm_path if p.llvm_path else ''}: {p.message}" for p in probes)
    return VariantChoice(
        "scalar_rgb",
        "neither CUDA nor LLVM is usable (" + why + "). scalar_rgb traces one ray at a "
        "time: expect minutes per small frame. Install LLVM >= 16 (e.g. Debian's libllvm19) "
        "or set DRJIT_LIBLLVM_PATH",
        None,
        probes,
    )


_ACTIVE: VariantChoice | None = None


def active_choice() -> VariantChoice | None:
    """The choice made by `mitsuba()` in this process, or None before the first call."""
    return _ACTIVE


def mitsuba(force: str | None = None):
    """The `mitsuba` module with this process's variant set (chosen on the first call, then fixed).

    The first call probes (unless RIGSIM_MI_VARIANT is set), exports the decision to the environment
    for child processes, imports Mitsuba and sets the variant. A scalar fallback warns once.
    """
    global _ACTIVE
    if _ACTIVE is not None:
        if force and force != _ACTIVE.variant:
            raise VariantError(
                f"the Mitsuba variant is already {_ACTIVE.variant!r} in this process; "
                f"cannot switch to {force!r} (Dr.Jit state is per variant)"
            )
        import mitsuba as mi

        return mi
    # If Dr.Jit is already imported (by the caller), its libLLVM is fixed for this process: only the
    # library it was started with can be probed.
    choice = choose_variant(force, llvm_candidates=[] if "drjit" in sys.modules else None)
    os.environ[INHERITED_ENV] = choice.variant
    if choice.llvm_path:
        os.environ[LLVM_ENV] = choice.llvm_path
    import mitsuba as mi

    if choice.variant not in mi.variants():
        raise VariantError(f"Mitsuba {mi.__version__} has no variant {choice.variant!r}; compiled: {mi.variants()}")
    mi.set_variant(choice.variant)
    _ACTIVE = choice
    if choice.is_scalar and not choice.forced:
        warnings.warn(f"rigsim.render: using Mitsuba scalar_rgb: {choice.reason}", ScalarFallbackWarning, stacklevel=2)
    return mi


def set_thread_count(n: int | None) -> None:
    """Dr.Jit worker threads of this process (None: all cores). Call after `mitsuba()`."""
    import drjit as dr

    if n is not None:
        dr.set_thread_count(max(1, int(n)))


def doctor_report(try_cuda: bool = True) -> dict[str, Any]:
    """Everything `rigsim doctor` prints: versions, libLLVM candidates, each probe, the decision (a
    RIGSIM_MI_VARIANT set by the user wins; the probes are reported anyway)."""
    choice = choose_variant(try_cuda=try_cuda, use_env=False)
    decision = choice.to_dict()
    if os.environ.get(VARIANT_ENV):
        decision = choose_variant(force=os.environ[VARIANT_ENV]).to_dict()
        decision["reason"] = f"forced by {VARIANT_ENV} (probing alone would choose {choice.variant})"
    info: dict[str, Any] = {}
    for p in choice.probes:
        info.update(p.info)
    return {
        "python": sys.version.split()[0],
        "decision": decision,
        "probes": [
            {"variant": p.variant, "llvm_path": p.llvm_path, "ok": p.ok, "message": p.message} for p in choice.probes
        ],
        "drjit": info.get("drjit"),
        "mitsuba": info.get("mitsuba"),
        "llvm_version": info.get("llvm_version"),
        "llvm_libraries": system_llvm_libraries(),
        "env": {k: os.environ[k] for k in (VARIANT_ENV, INHERITED_ENV, LLVM_ENV, LLVM_SEARCH_ENV) if k in os.environ},
        "cpu_count": os.cpu_count(),
    }


__all__ = [
    "VariantChoice",
    "VariantError",
    "ProbeResult",
    "ScalarFallbackWarning",
    "choose_variant",
    "probe_variant",
    "system_llvm_libraries",
    "mitsuba",
    "active_choice",
    "set_thread_count",
    "doctor_report",
    "PREFERENCE",
]
