# Training recipe `cpu-finetune`: the second block of docs/results.md at CPU scale. The things-only CPU model
# (omnids/weights/omnids-cpu-things.pt) is fine-tuned end to end on the house and urban-sunny training
# frames, the CPU counterpart of `paper-finetune` (house + Sunny). The model comes from --init; this
# recipe only sets the schedule:
#   omnids train --config cpu-finetune --init omnids/weights/omnids-cpu-things.pt \
#       --data runs/r16/house runs/r16/urban-sunny --weights 1 1 --split train --out runs/r16/finetune
# lr 1e-4 is half the main training's peak (as `paper-finetune`); 300 steps of batch 2 = 600 samples,
# 7.5 passes over the 80 frames.
description: "CPU-scale fine-tuning of a trained model on house + urban sunny (docs/results.md, block 2)"
requires_init: true
base: tiny
train:
  steps: 300
  batch_size: 2
  lr: 1.0e-4
  ckpt_every: 25
  log_every: 5
  val_every: 100
