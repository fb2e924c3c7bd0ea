"""The real-capture figure of docs/results.md: the four input fisheyes, the classical sweep and OmniDS models
on one real frame (no GT), as one PNG per capture.

    python bench/reference_figure.py --data ../shared/reference/sunny_single --frame 1 --image-scale 0.125 \\
        --model "shipped=omnids/weights/omnids-cpu.pt" --model "things only=omnids/weights/omnids-cpu-things.pt" \\
        --out runs/r16/figure-sunny --png docs/img/results_sunny.png

--image-scale is what the models need to see about 96 x 100 pixels per camera (0.125 for 768 x 800 images,
0.0625 for itbt's 1532 x 1600); the sweep runs at twice that (about 192 x 200 pixels, as in `make demo`).
All panoramas share one colour scale (inverse depth in 1/m, magma, 0 to the 99th percentile of the sweep's
values; brighter is nearer; black = no estimate).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", required=True, help="an OmniMVS-layout capture (GT not needed)")
    p.add_argument("--frame", type=int, default=1)
    p.add_argument("--image-scale", type=float, required=True, help="image scale for the models (and the sweep)")
    p.add_argument(
        "--input-size", default=None, help="HEIGHTxWIDTH pixels per camera for the models instead of --image-scale"
    )
    p.add_argument("--sweep-scale", type=float, default=None, help="image scale for the sweep [2 x --image-scale]")
    p.add_argument("--model", action="append", default=[], metavar="NAME=CHECKPOINT")
    p.add_argument("--title", default=None)
    p.add_argument("--out", required=True, help="folder for the predictions")
    p.add_argument("--png", required=True, help="the figure")
    args = p.parse_args(argv)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from omnids.run import run_predict
    from rigsim import OmniMVSDataset
    from rigsim.colour import InvDepthScale
    from rigsim.dataset import read_invdepth_tiff

    out = Path(args.out)
    ds = OmniMVSDataset.open(args.data)
    frames = str(args.frame)
    panels: list[tuple[str, Path]] = []
    sweep_dir = out / "sweep"
    if not (sweep_dir / "prediction.json").is_file():
        run_predict(
            args.data,
            str(sweep_dir),
            method="sweep",
            frames=frames,
            image_scale=args.sweep_scale or 2 * args.image_scale,
            progress=False,
        )
    panels.append(("classical sweep", sweep_dir))
    for spec in args.model:
        name, _, ckpt = spec.partition("=")
        folder = out / "".join(c if c.isalnum() else "_" for c in name)
        if not (folder / "prediction.json").is_file():
            run_predict(
                args.data,
                str(folder),
                method="omnids",
                checkpoint=ckpt,
                frames=frames,
                image_scale=None if args.input_size else args.image_scale,
                input_size=args.input_size,
                progress=False,
            )
        panels.append((f"OmniDS {name}", folder))
    maps = [read_invdepth_tiff(folder / f"{args.frame:05d}.tiff") for _, folder in panels]
    scale = InvDepthScale.fit(maps[0], np.isfinite(maps[0]))  # the sweep's 99th percentile, for every panel
    images = ds.read_images(args.frame)
    n_cam = len(images)
    fig = plt.figure(figsize=(12, 2.6 + 2.0 * len(panels)))
    grid = fig.add_gridspec(1 + len(panels), n_cam, height_ratios=[1.35] + [1.0] * len(panels))
    for k, img in enumerate(images):
        ax = fig.add_subplot(grid[0, k])
        ax.imshow(img, cmap=None if img.ndim == 3 else "gray")
        ax.set_title(f"cam{k + 1}", fontsize=9)
        ax.axis("off")
    for i, ((name, _), m) in enumerate(zip(panels, maps)):
        ax = fig.add_subplot(grid[1 + i, :])
        ax.imshow(scale.rgb(m, np.isfinite(m)), aspect="auto")
        ax.set_title(name, fontsize=10, loc="left")
        ax.set_xticks(np.linspace(0, m.shape[1], 5))
        ax.set_xticklabels(["-180°", "-90°", "0°", "90°", "180°"], fontsize=8)
        ax.set_yticks([0, m.shape[0] / 2, m.shape[0]])
        ax.set_yticklabels(["up 45°", "0°", "down 45°"], fontsize=8)
        fig.colorbar(scale.mappable(), ax=ax, fraction=0.02, pad=0.01).set_label("inverse depth (1/m)", fontsize=8)
    fig.suptitle(
        args.title
        or f"{Path(args.data).name}, frame {args.frame}: inverse depth (1/m), shared scale 0-{scale.vmax:.2f}",
        fontsize=11,
    )
    fig.tight_layout()
    Path(args.png).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.png, dpi=80)
    print(args.png)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
