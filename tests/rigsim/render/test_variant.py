"""Variant selection: probing, the scalar fallback, and the scalar variant's agreement with the JIT one."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from mi_variant import child_env

from rigsim.render import variant as v

pytestmark = pytest.mark.render


_env = child_env  # no variant forced or inherited, then the overrides (tests/support/mi_variant.py)


def test_import_rigsim_render_does_not_import_mitsuba():
    code = (
        "import sys, rigsim.render, rigsim.extras, rigsim.riginfo, omnirig.cli.rigsim; "
        "print('mitsuba' in sys.modules, 'drjit' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, env=_env()).stdout
    assert out.split() == ["False", "False"]


def test_choice_is_a_variant_that_renders():
    choice = v.choose_variant(try_cuda=False, llvm_candidates=[], use_env=False)
    assert choice.variant in v.PREFERENCE and choice.reason
    if choice.variant == "llvm_ad_rgb":
        assert choice.probes[-1].ok and choice.probes[-1].info["llvm"]


def test_forced_variant_skips_probing(mi_variant):
    mi_variant("scalar_rgb")
    choice = v.choose_variant()
    assert choice.variant == "scalar_rgb" and choice.forced and not choice.probes
    with pytest.raises(v.VariantError, match="not a Mitsuba variant"):
        v.choose_variant(force="banana")


def test_a_missing_llvm_falls_back_to_scalar_with_a_warning():
    code = (
        "import warnings\n"
        "from rigsim.render.variant import mitsuba, active_choice\n"
        "with warnings.catch_warnings(record=True) as w:\n"
        "    warnings.simplefilter('always')\n"
        "    mi = mitsuba()\n"
        "print(mi.variant(), [x.category.__name__ for x in w], active_choice().reason[:60])\n"
    )
    env = _env(DRJIT_LIBLLVM_PATH="/nonexistent/libLLVM.so", RIGSIM_LLVM_SEARCH="")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("scalar_rgb ['ScalarFallbackWarning']")
    assert "neither CUDA nor LLVM" in out.stdout


@pytest.mark.skipif(
    not any("LLVM-15" in p or "LLVM-14" in p for p in v.system_llvm_libraries()),
    reason="no LLVM 14/15 on this machine to show the crash",
)
def test_an_llvm_that_aborts_dr_jit_is_rejected_by_the_child_probe():
    old = next(p for p in v.system_llvm_libraries() if "LLVM-15" in p or "LLVM-14" in p)
    probe = v.probe_variant("llvm_ad_rgb", old)
    assert not probe.ok and probe.message


def test_system_llvm_search_is_newest_first(monkeypatch, tmp_path):
    for name in ("libLLVM-14.so", "libLLVM.so.19.1", "libLLVM-15.so.1"):
        (tmp_path / name).write_bytes(b"")
    monkeypatch.setenv(v.LLVM_SEARCH_ENV, str(tmp_path / "libLLVM*"))
    names = [os.path.basename(p) for p in v.system_llvm_libraries()]
    assert names == ["libLLVM.so.19.1", "libLLVM-15.so.1", "libLLVM-14.so"]


_TINY_FRAME = r"""
import json, sys, numpy as np, scenes
from rigsim import load_rig, ErpGrid
from rigsim.render.frame import RenderSettings, RigRenderer
from rigsim.render.groundtruth import GroundTruthSettings
rig = load_rig("omnimvs-urban").scaled(0.03125).rig
settings = RenderSettings(spp=1, max_depth=2, denoise=sys.argv[1], gt=GroundTruthSettings(ErpGrid(20, 40, 90.0)))
scene = scenes.build_scene("analytic", {"shape": "spheres", "texture_res": 16, "subdivisions": 1},
                           np.random.default_rng(0))
r = RigRenderer(rig, settings)
res = r.render(scene, 1)
print(json.dumps({"variant": r.variant, "invdepth": res.erp.invdepth.tolist(), "instance": res.erp.instance.tolist(),
                  "visibility": res.erp.visibility.tolist(), "range": res.fisheye.range_m[0].tolist(),
                  "image_mean": float(np.mean(res.images[0])), "shape": list(res.images[0].shape)}))
"""


def _tiny(variant: str, denoise: str = "oidn") -> dict:
    out = subprocess.run(
        [sys.executable, "-c", _TINY_FRAME, denoise],
        capture_output=True,
        text=True,
        timeout=600,
        env=_env(**{v.VARIANT_ENV: variant}),
    )
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_scalar_variant_renders_and_agrees_with_the_jit_ground_truth():
    jit = v.choose_variant(try_cuda=False, llvm_candidates=[], use_env=False)
    if jit.variant == "scalar_rgb":
        pytest.skip("no JIT variant to compare with")
    # the scalar fallback renders all a user gets (the denoiser's albedo and normal passes too); the JIT frame is
    # only the ground truth to compare with, so it skips the denoiser (and the child's import of torch: half its time)
    a, b = _tiny("scalar_rgb"), _tiny(jit.variant, denoise="none")
    assert a["variant"] == "scalar_rgb" and b["variant"] == jit.variant
    assert a["shape"] == b["shape"] == [24, 25, 3] and a["image_mean"] > 0
    np.testing.assert_allclose(np.array(a["invdepth"]), np.array(b["invdepth"]), rtol=1e-5)
    np.testing.assert_allclose(np.array(a["range"]), np.array(b["range"]), rtol=1e-5)
    inst_a, inst_b = np.array(a["instance"]), np.array(b["instance"])
    assert (inst_a == inst_b).mean() > 0.99
    assert (np.array(a["visibility"]) == np.array(b["visibility"])).mean() > 0.99
