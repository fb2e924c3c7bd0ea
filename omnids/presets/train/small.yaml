# Training preset `small`: the CPU-sized `small` model preset (192x200 inputs, 80x320 inner grid).
description: "CPU-scale training of the small model preset"
model_preset: small
train:
  steps: 20000
  batch_size: 2
  lr: 2.0e-4
  ckpt_every: 500
  val_every: 2000
