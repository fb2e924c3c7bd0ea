"""The smallest `rigsim render` command line the render tests share: the analytic spheres at 1/16 scale."""

from __future__ import annotations

TINY_SCENE = ["--scene", "analytic", "-p", "shape=spheres", "-p", "texture_res=32", "-p", "subdivisions=2"]
TINY_RIG = ["--rig", "omnimvs-urban", "--scale", "0.0625"]
TINY_RENDER = [
    *TINY_SCENE,
    *TINY_RIG,
    *("--spp", "2", "--max-depth", "3", "--denoise", "none", "--erp", "40x80@90", "--seed", "7", "--no-progress"),
]
"""Options of `rigsim render` without --frames and --out (2 spp, no denoiser, 40x80 GT grid, seed 7).

No denoiser: these renders test the executors, the faults and the resume, and the denoiser would import torch in
every child process and Ray worker (seconds each). tests/rigsim/render/test_denoise.py tests it, and
test_generate.py's spawned `--jobs 2` pool renders it in other processes to the same bytes."""
