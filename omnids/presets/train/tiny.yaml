# Training preset `tiny`: a CPU smoke-scale run of the `tiny` model preset (minutes on a laptop).
description: "CPU smoke-scale training of the tiny model preset"
model_preset: tiny
train:
  steps: 2000
  batch_size: 2
  lr: 1.0e-3
  ckpt_every: 100
  val_every: 250
