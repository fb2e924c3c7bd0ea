"""How memorisable are the scene families? Ground truth only, no image rendering (numbers in docs/scenes.md).

For each generator, builds frames 1..N (frame k's scene comes from `frame_seeds(seed, k)`, exactly as
`rigsim render` draws it), casts the ERP ground truth from the rig origin on the legacy 160 x 640 grid
with the exact ray caster, and reports per family:

* `valid_pct`: the share of ERP pixels whose GT inverse index is valid (spec 6.3: sky, and anything
  closer than the rig's min depth, is invalid), mean over the frames and the worst frame;
* `object_pct` (things only): the share of valid pixels whose hit is an object (not the enclosure);
* `prior_mad_idx`: how well a blind prior predicts a held-out frame: the per-pixel median GT inverse
  index of the other N-1 frames (valid pixels only) against the held-out frame, mean absolute index
  difference over its valid pixels (pixels where no other frame is valid count as the prior index 0,
  far), averaged with each of the N frames held out in turn; `prior_mad_rel` is that over the mean GT
  index of the held-out frames (`mean_gt_idx`): nearer scenes have larger indices, so compare both.

    .venv/bin/python bench/bench_scene_prior.py --families things,urban,house,stress --frames 7
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def family_gt(name: str, frames: list[int], seed: int, params: dict, min_depth_m: float | None, rig: str):
    """(list of (index map, valid, object mask) per frame, seconds) for one generator."""
    from rigsim.erp import ERP_PRESETS
    from rigsim.invdepth import InverseDepthIndex, gt_index_and_valid, range_to_invdepth
    from rigsim.presets import load_rig
    from rigsim.render.generate import SceneSource, frame_seeds
    from rigsim.render.raycast import RayCaster
    from rigsim.render.translate import scene_to_mitsuba

    cfg = load_rig(rig)
    index = InverseDepthIndex(min_depth_m or cfg.min_depth_m, 192)
    dirs = ERP_PRESETS["legacy"].directions()
    source = SceneSource(generator=name, params=params)
    out = []
    t0 = time.perf_counter()
    for k in frames:
        rng, _ = frame_seeds(seed, k)
        scene = source.build(rng, cfg.rig.radius_m())
        mscene = scene_to_mitsuba(scene)
        hits = RayCaster(mscene).cast(np.zeros(3), dirs)
        invdepth, _ = range_to_invdepth(hits.range_m)
        g, valid = gt_index_and_valid(invdepth.astype(np.float32), index)
        enclosure = np.array(["enclosure" in o.tags for o in scene.objects] + [False])
        obj = hits.hit & ~enclosure[hits.object_index]
        out.append((g, valid, obj))
    return out, time.perf_counter() - t0


def prior_mad(maps) -> tuple[float, float]:
    """Leave-one-out blind prior: for each frame, the per-pixel median GT index of the other frames (valid
    pixels only; 0, far, where none is valid) against that frame, mean absolute index difference over its
    valid pixels. Returns (mean over the held-out frames, the same divided by their mean GT index)."""
    import warnings

    stack = np.stack([np.where(v, g, np.nan) for g, v, _ in maps])
    mads, means = [], []
    for k, (g, v, _) in enumerate(maps):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN pixels: no training frame is valid there
            prior = np.nanmedian(np.delete(stack, k, axis=0), axis=0)
        prior = np.where(np.isnan(prior), 0.0, prior)
        mads.append(float(np.abs(prior[v] - g[v]).mean()))
        means.append(float(g[v].mean()))
    return float(np.mean(mads)), float(np.mean(mads) / np.mean(means))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--families", default="things,urban,house,stress", help="comma-separated generators")
    ap.add_argument("--frames", type=int, default=7, help="frames 1..N, each held out in turn (default: 7)")
    ap.add_argument("--seed", type=int, default=0, help="base seed (default: 0)")
    ap.add_argument("--rig", default="omnimvs-urban", help="rig preset (default: omnimvs-urban)")
    ap.add_argument("--min-depth", type=float, default=None, help="min depth in metres (default: the rig's)")
    ap.add_argument("-p", "--param", action="append", default=[], help="FAMILY.KEY=VALUE generator parameter")
    ap.add_argument("--json", type=Path, default=None, help="write the results here")
    args = ap.parse_args(argv)
    from omnicore.typed import parse_override

    per_family: dict[str, dict] = {}
    for text in args.param:
        keys, value = parse_override(text)
        per_family.setdefault(keys[0], {})[".".join(keys[1:])] = value
    results = {}
    for name in args.families.split(","):
        maps, secs = family_gt(
            name, list(range(1, args.frames + 1)), args.seed, per_family.get(name, {}), args.min_depth, args.rig
        )
        valid = [float(v.mean()) * 100 for _, v, _ in maps]
        obj = [float((o & v).sum() / max(v.sum(), 1)) * 100 for _, v, o in maps]
        results[name] = {
            "valid_pct_mean": round(float(np.mean(valid)), 2),
            "valid_pct_min": round(float(np.min(valid)), 2),
            "object_pct_mean": round(float(np.mean(obj)), 2),
            "object_pct_min": round(float(np.min(obj)), 2),
            "object_pct_max": round(float(np.max(obj)), 2),
            "prior_mad_idx": round(prior_mad(maps)[0], 2),
            "prior_mad_rel": round(prior_mad(maps)[1], 3),
            "mean_gt_idx": round(float(np.mean([g[v].mean() for g, v, _ in maps])), 2),
            "seconds": round(secs, 1),
        }
        print(name, json.dumps(results[name]), flush=True)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
