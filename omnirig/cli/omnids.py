"""`omnids`: train, distill, predict, evaluate and time the OmniDS network (and the sweep baseline).

Thin wrappers over omnids.run; every command prints what it wrote. `omnids COMMAND --help` explains each.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys

from omnicore.cli import run_main
from omnirig.cli import refuse_out_in_dataset

EPILOG = """examples:
  omnids train --config tiny --data runs/things --val runs/things_test --out runs/tiny1 train.steps=500
  omnids train --config tiny --data runs/things --out runs/tiny1 --resume      # after Ctrl-C / SIGTERM
  omnids train --config paper-things --data OMNITHINGS --val OMNITHINGS --out runs/paper --dino-weights W.pth
  omnids train --config sunny-ablation --variant t3b --data SUNNY --val SUNNY --out runs/ablation-t3b
  omnids predict --checkpoint runs/tiny1/model.pt --data runs/things_test --out runs/pred
  omnids predict --method sweep --data runs/things_test --out runs/pred_sweep
  omnids eval --method sweep --data runs/things_test --out runs/eval_sweep
  omnids eval --method prior --train runs/things --data runs/things_test --out runs/eval_prior
  omnids eval --method sweep --data runs/things_test --out runs/eval_sweep_la --look-away
  omnids distill --teacher runs/tiny1/model.pt --data runs/things --out runs/student
  omnids train --config tiny --init runs/student/model.pt --data runs/house --out runs/finetune
  omnids export --checkpoint runs/tiny1/model.pt --format onnx --rig omnimvs-urban --out runs/tiny1.onnx
  omnids predict --onnx runs/tiny1.onnx --data runs/things_test --out runs/pred_onnx
  omnids latency --config small
  omnids demo --out runs/demo
"""


THREADS_HELP = (
    "torch CPU threads: an integer, or auto = the cores not busy with other work when the command starts "
    "(fewer threads than cores run faster on a shared machine; recorded in the run) (default: auto)"
)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="omnids",
        description="OmniDS omnidirectional depth network: training, distillation, prediction, evaluation.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = p.add_subparsers(dest="command", required=True)

    t = sub.add_parser(
        "train",
        help="train OmniDS on OmniMVS-layout datasets (or fine-tune with --init)",
        description="Train OmniDS on one or more OmniMVS-layout datasets (mixed by --weights) into the run folder "
        "--out, from a preset or YAML run config; --init fine-tunes a checkpoint, --resume continues a run.",
    )
    t.add_argument(
        "--config",
        default="tiny",
        help="training preset (tiny, small, paper, paper-things, paper-finetune, "
        "sunny-ablation, ...; omnids/presets/train/) or a YAML run config (default: tiny)",
    )
    t.add_argument("--variant", help="a named model variant of the config (e.g. t3b of sunny-ablation: a Table 3 row)")
    t.add_argument("--data", nargs="+", required=True, help="dataset folder(s), mixed by --weights")
    t.add_argument("--weights", nargs="+", type=float, help="relative sampling weight per dataset (default: equal)")
    t.add_argument("--split", default="train", help="training split of each dataset (default: train)")
    t.add_argument("--val", help="dataset folder to validate on with the benchmark's scoring")
    t.add_argument("--val-split", default="test", help="split of --val (default: test)")
    t.add_argument("--val-frames", type=int, default=0, help="validate on at most this many frames (default: all)")
    t.add_argument("--out", required=True, help="run folder (checkpoints, logs, run.json)")
    t.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in --out exactly where it stopped (also "
        "after Ctrl-C or SIGTERM, which write RUN/last.pt before exiting 130 / 143)",
    )
    t.add_argument("--init", help="start from this model checkpoint (e.g. a distilled student) and its config")
    t.add_argument("--dino-weights", help="local DINOv3 weights file (Meta .pth, timm or HF safetensors)")
    t.add_argument("--no-augment", action="store_true", help="no photometric augmentation")
    t.add_argument("--seed", type=int, help="seed (same as train.seed=N)")
    t.add_argument("--threads", default="auto", help=THREADS_HELP + " (same as train.threads=N)")
    t.add_argument(
        "--compile",
        action="store_true",
        help="run the training steps through torch.compile after a first step that compiles for minutes; needs a "
        "C++ compiler on CPU; measure a few hundred steps against eager on your run first (same as "
        "train.compile=true; docs/training.md, Speed)",
    )
    t.add_argument("overrides", nargs="*", help="dotted key=value, e.g. model.update.iters=4 train.steps=100")

    d = sub.add_parser(
        "distill",
        help="distil the dual-stream encoder into the MobileNetV2 student (paper 3.6)",
        description="Distil the dual-stream encoder of a trained --teacher into the MobileNetV2 student "
        "(paper section 3.6); the student run folder --out ends with model.pt.",
    )
    d.add_argument("--teacher", required=True, help="model checkpoint of the trained dual-stream network")
    d.add_argument("--data", nargs="+", required=True, help="dataset folder(s)")
    d.add_argument(
        "--config",
        default="distill",
        help="training preset or YAML run config whose train section is "
        "used (the model is the teacher's) (default: distill: 1 epoch, AdamW lr 5e-4, wd 1e-5)",
    )
    d.add_argument("--split", default="train", help="training split of each dataset (default: train)")
    d.add_argument("--out", required=True, help="run folder of the student (checkpoints, logs, model.pt)")
    d.add_argument("--resume", action="store_true", help="continue the run in --out exactly where it stopped")
    d.add_argument("--seed", type=int, help="seed (same as train.seed=N)")
    d.add_argument("--threads", default="auto", help=THREADS_HELP + " (same as train.threads=N)")
    d.add_argument("overrides", nargs="*", help="train.steps=..., train.lr=...")

    for name, helptext, description in (
        (
            "predict",
            "write predictions that `omnibench score` reads",
            "Predict the inverse depth of every frame of --data with the network, the classical sweep or the "
            "blind prior, and write them to --out in the form `omnibench score` reads.",
        ),
        (
            "eval",
            "predict, then score with omnibench (results.json)",
            "Predict as `omnids predict`, then score the predictions with omnibench into --out/results.json.",
        ),
    ):
        q = sub.add_parser(name, help=helptext, description=description)
        q.add_argument("--data", required=True, help="OmniMVS-layout folder, or a raw capture (config.yaml + cam*/)")
        q.add_argument("--out", required=True, help="output folder (never in or below a dataset folder)")
        q.add_argument(
            "--method",
            default="omnids",
            choices=["omnids", "sweep", "prior"],
            help="omnids (the network), sweep (the classical baseline) or prior (the blind prior: the per-pixel "
            "median GT of the --train datasets, reads no image) (default: omnids)",
        )
        q.add_argument(
            "--train",
            help="with --method prior: comma list of training datasets whose --train-split GT the prior is the "
            "median of, e.g. runs/things_train,runs/house_train",
        )
        q.add_argument("--train-split", default="train", help="split of every --train dataset (default: train)")
        q.add_argument(
            "--prior-cache",
            help="folder of cached priors (default: $OMNIBENCH_CACHE/omnids-prior, else ~/.cache/omnibench/omnids-prior)",
        )
        q.add_argument("--checkpoint", help="model checkpoint (default: the shipped CPU model)")
        q.add_argument(
            "--onnx",
            help="run this ONNX model with onnxruntime instead (exported by `omnids export`, or any model under the "
            "contract of docs/model.md 'Bring your own model (ONNX)'); --device cuda uses the CUDAExecutionProvider "
            "where onnxruntime has it",
        )
        q.add_argument(
            "--frames",
            help="split name or range, e.g. test or 701-1000 (default: test if present, else the config's frame list)",
        )
        q.add_argument("--iters", type=int, help="refinement iterations (default: the model's)")
        q.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N (default: cpu)")
        q.add_argument("--threads", default="auto", help=THREADS_HELP)
        q.add_argument(
            "--input-size",
            help="pixels per camera fed to the network or the sweep, HEIGHTxWIDTH, e.g. 96x100 (printed when run) "
            "(default: the network: the size its checkpoint was trained at; the sweep: the data's own images)",
        )
        # the older relative form of --input-size (the data's images times this factor), kept for a release
        q.add_argument("--image-scale", type=float, help=argparse.SUPPRESS)
        q.add_argument("--point-cloud", action="store_true", help="also write coloured PLY point clouds")
        q.add_argument(
            "--png-max-invdepth",
            type=float,
            help="top of the colour scale of the %%05d.png previews in 1/m, shared by every frame (e.g. 0.5 = 2 m "
            "and nearer saturate) (default: each frame's 99th percentile)",
        )
        if name == "eval":
            q.add_argument(
                "--protocol",
                default="full",
                choices=["legacy", "full"],
                help="as omnibench score --protocol: legacy (the reference's five numbers) or full (default: %(default)s)",
            )
            q.add_argument(
                "--look-away",
                action="store_true",
                help="also run the method with every frame given the next frame's camera images and write "
                "lookaway.json: MAE(other images) / MAE(true images); about 1.0 means the method guesses",
            )

    ex = sub.add_parser(
        "export",
        help="export a checkpoint (full network or student) to ONNX for one rig and image size",
        description="Write CHECKPOINT as one ONNX file under the suite's contract (docs/model.md, 'Bring your own "
        "model (ONNX)'): the rig's sweep grids are baked in, so the file serves this rig at this image size only "
        "(printed). onnxruntime and PyTorch are compared on a seeded random input before the file is written.",
    )
    ex.add_argument("--checkpoint", help="model checkpoint (default: the shipped CPU model)")
    ex.add_argument("--format", default="onnx", choices=["onnx"], help="output format (default: onnx)")
    ex.add_argument("--out", required=True, help="the .onnx file to write")
    rig_from = ex.add_mutually_exclusive_group(required=True)
    rig_from.add_argument("--rig", help="rig preset (omnimvs-urban, itbt, ...) or a config.yaml")
    rig_from.add_argument("--data", help="take the rig from this dataset's config.yaml")
    ex.add_argument(
        "--input-size",
        help="pixels per camera the file is built for, HEIGHTxWIDTH, e.g. 96x100 (printed) (default: the size "
        "`omnids predict --checkpoint` feeds: the one the checkpoint was trained at)",
    )
    # the older relative form of --input-size (the rig's images times this factor), kept for a release
    ex.add_argument("--image-scale", type=float, help=argparse.SUPPRESS)
    ex.add_argument("--iters", type=int, help="refinement iterations, unrolled into the graph (default: the model's)")
    ex.add_argument("--opset", type=int, default=18, help="ONNX opset (default: 18)")
    ex.add_argument("--seed", type=int, default=0, help="seed of the random parity-check input (default: 0)")
    ex.add_argument("--force", action="store_true", help="replace --out if it exists")

    lat = sub.add_parser(
        "latency",
        help="batch-1 forward latency with burn-in and device synchronisation",
        description="Time batch-1 forward passes of a model (random weights of --config, or --checkpoint) for a "
        "rig on a device: --burn-in untimed runs, then --runs timed ones with device synchronisation.",
    )
    lat.add_argument("--config", default="small", help="preset or YAML (random weights) (default: small)")
    lat.add_argument("--checkpoint", help="time this checkpoint instead")
    lat.add_argument("--rig", default="omnimvs-urban", help="rig preset or config.yaml (default: omnimvs-urban)")
    lat.add_argument("--device", default="cpu", help="cpu, cuda or cuda:N (default: cpu)")
    lat.add_argument("--runs", type=int, default=10, help="timed runs (default: 10)")
    lat.add_argument("--burn-in", type=int, default=3, help="untimed runs first (default: 3)")
    lat.add_argument("overrides", nargs="*", help="dotted model overrides, e.g. model.update.iters=4")

    dm = sub.add_parser("demo", help="render a small dataset, run the methods, benchmark them, write a report")
    from omnirig.demo import configure_parser as configure_demo  # the workflow package, one level up

    configure_demo(dm)
    return p


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO, format="%(levelname)s %(name)s: %(message)s"
    )
    return run_main(f"omnids {args.command}", lambda: _dispatch(args))


def _check_names(args: argparse.Namespace) -> None:
    """Refuse a mistyped dataset folder or rig in a fraction of a second: torch and timm (seconds to import)
    are imported only after this."""
    from rigsim import OmniMVSDataset, load_rig

    refuse_out_in_dataset(args)  # every command that writes: never into (or below) a dataset folder
    if args.command in ("predict", "eval"):
        OmniMVSDataset.open(args.data)
    elif args.command == "latency" and not args.checkpoint:
        load_rig(args.rig)
    elif args.command == "export":
        OmniMVSDataset.open(args.data) if args.data else load_rig(args.rig)


def _latency_table(r: dict) -> str:
    """The latency numbers as the small fixed-width table the other commands print."""
    head = f"{'':24}{'mean ms':>10}{'median ms':>11}{'min ms':>10}"
    row = f"{'forward, batch 1':24}{r['mean_ms']:>10.1f}{r['median_ms']:>11.1f}{r['min_ms']:>10.1f}"
    return f"omnids latency | {r['device']} | {r['runs']} timed runs after {r['burn_in']} untimed\n{head}\n{row}"


def _dispatch(args: argparse.Namespace) -> int:
    _check_names(args)
    from omnids import run
    from omnids.engine import TrainingInterrupted, parse_threads

    threads = parse_threads(args.threads) if hasattr(args, "threads") else None
    thread_override = [f"train.threads={threads}"]  # --threads as train.threads ...
    if any(o.startswith("train.threads=") for o in getattr(args, "overrides", [])):
        thread_override = []  # ... unless the overrides name it themselves

    try:
        if args.command == "train":
            overrides = list(args.overrides) + ([f"train.seed={args.seed}"] if args.seed is not None else [])
            overrides += thread_override + (["train.compile=true"] if args.compile else [])
            res = run.run_train(
                args.config,
                args.data,
                args.out,
                overrides,
                weights=args.weights,
                split=args.split,
                val=args.val,
                val_split=args.val_split,
                val_frames=args.val_frames,
                resume=args.resume,
                init=args.init,
                dino_weights=args.dino_weights,
                augment=not args.no_augment,
                variant=args.variant,
            )
            print(f"trained to step {res.step}, last loss {res.last_loss:.4f}; model: {args.out}/model.pt")
            if res.validation:
                print("validation:", json.dumps(res.validation[-1]))
        elif args.command == "distill":
            overrides = list(args.overrides) + ([f"train.seed={args.seed}"] if args.seed is not None else [])
            overrides += thread_override
            res = run.run_distill(
                args.teacher, args.data, args.out, overrides, split=args.split, resume=args.resume, config=args.config
            )
            print(f"distilled to step {res.step}, last loss {res.last_loss:.5f}; student model: {args.out}/model.pt")
        elif args.command in ("predict", "eval"):
            import torch

            torch.set_num_threads(threads)  # recorded in prediction.json (environment)
            kw = dict(
                method=args.method,
                checkpoint=args.checkpoint,
                frames=args.frames,
                iters=args.iters,
                device=args.device,
                point_clouds=args.point_cloud,
                image_scale=args.image_scale,
                input_size=args.input_size,
                train=[t.strip() for t in (args.train or "").split(",") if t.strip()],
                train_split=args.train_split,
                prior_cache_dir=args.prior_cache,
                onnx=args.onnx,
                png_max_invdepth_per_m=args.png_max_invdepth,
            )
            if args.command == "predict":
                s = run.run_predict(args.data, args.out, **kw)
                print(f"wrote {len(s.frames)} predictions to {s.out_dir} ({s.seconds_per_frame:.2f} s/frame)")
            else:
                r = run.run_eval(args.data, args.out, protocol=args.protocol, look_away=args.look_away, **kw)
                from benchmark.results import Results

                print(Results.read(r["results"]).format_table(regions=False))
                print(f"results: {r['results']}")
                if args.look_away:
                    print(r["look_away_line"])
                    print(f"look-away: {args.out}/lookaway.json")
        elif args.command == "export":
            from omnids.export import export_onnx
            from rigsim import OmniMVSDataset, load_rig

            rig_config = OmniMVSDataset.open(args.data).config if args.data else load_rig(args.rig)
            ckpt = args.checkpoint or run.default_checkpoint()
            if ckpt is None:
                raise run.CheckpointError("--checkpoint: none given and no shipped model found")
            s = export_onnx(
                ckpt,
                rig_config,
                args.out,
                args.iters,
                args.image_scale,
                args.opset,
                args.seed,
                args.force,
                input_size=args.input_size,
            )
            print(f"network input: {s.input_size} px per camera ({s.input_size_from})")
            print(s.description)
            print(
                f"wrote {s.out} ({s.bytes / 1e6:.1f} MB, exported in {s.seconds:.1f} s); onnxruntime vs PyTorch on the "
                f"check input: max |diff| {s.parity_max_abs_index:.2e} index units ({s.providers[0]})"
            )
        elif args.command == "latency":
            from omnids import factory
            from omnids.checkpoint import load_checkpoint
            from omnids.config import config_from_dict
            from rigsim import load_rig

            rig_config = load_rig(args.rig)
            if args.checkpoint:
                model, ckpt = load_checkpoint(args.checkpoint, rig_config)
                cfg = config_from_dict(ckpt["config"])
            else:
                cfg = run.load_run_config(args.config, list(args.overrides)).model
                model = factory.build_model(cfg, rig_config)
            print(_latency_table(run.measure_latency(model, rig_config, cfg, args.device, args.runs, args.burn_in)))
        elif args.command == "demo":
            from omnirig.demo import run as run_demo

            return run_demo(args)
    except TrainingInterrupted as exc:
        print(f"omnids {args.command}: {exc}", file=sys.stderr)
        return exc.exit_code
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
