"""bench/gpu_check.py --smoke: the GPU check at tiny sizes on CPU, so that the script cannot rot before a
GPU run (docs/perf/gpu.md). Every section must run; CUDA-only parts must be recorded as skipped."""

from __future__ import annotations

import json

import pytest


@pytest.mark.slow  # about 18 s on 2 cores; `make test-slow` runs it (the option checks below stay in the default suite)
def test_smoke_runs_every_section(tmp_path, capsys, bench_script):
    pytest.importorskip("mitsuba")
    gpu_check = bench_script("gpu_check")
    out = tmp_path / "smoke"
    rc = gpu_check.main(["--smoke", "--out", str(out)])
    res = json.loads((out / "gpu_check.json").read_text())
    failed = {k: res[k].get("error") for k in ("render", "forward", "train") if not res[k].get("passed")}
    assert rc == 0 and res["passed"], failed
    assert res["smoke"] and res["environment"]["device"] == "cpu"
    # render: the CUDA half is skipped with a reason; the GT comparison ran (against a second LLVM render:
    # identical bytes, so every difference is exactly zero)
    r = res["render"]
    assert "cuda_ad_rgb" in r["skipped"] and set(r["scenes"]) == {"things", "urban"}
    assert all(s["llvm_ad_rgb"]["seconds_per_frame"] > 0 for s in r["scenes"].values())
    c = r["scenes"]["things"]["comparison"]
    assert c["invdepth_max_abs"] == 0.0 and c["visibility_diff_share"] == 0.0 and c["image_max_abs_z"] == 0.0
    # forward: both variants against the paper's numbers; bf16 latency is a CUDA-only measurement
    lat = res["forward"]["latency"]
    assert set(lat) == {"full/fp32", "distilled/fp32"} and "bf16" in res["forward"]["skipped"]
    assert all(v["median_ms"] > 0 and v["runs"] == 1 for v in lat.values())
    assert res["forward"]["sweep"]["seconds_per_frame"] > 0
    # training: loss falls and the resumed run repeats the uninterrupted one exactly
    assert "paper" in res["train"]["skipped"]
    for run in res["train"]["runs"].values():
        assert run["resume_same_losses"] and run["resume_first_differing_step"] is None
        assert run["loss_falls"]
    md = (out / "gpu_check.md").read_text()
    assert "GPU check (smoke, CPU)" in md and "148" in md and "102" in md


def test_bad_options_exit_2(tmp_path, capsys, bench_script):
    gpu_check = bench_script("gpu_check")
    assert gpu_check.main(["--out", str(tmp_path / "x"), "--sections", "render,nonsense"]) == 2
    assert "--sections" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
