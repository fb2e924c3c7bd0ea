# Training preset `paper`: the paper's schedule for the main training (section 4.2, "Training Schedule":
# 30 epochs on OmniThings, 9216 training frames). The paper gives neither the batch size nor the
# learning rate: batch 4 per GPU and a one-cycle AdamW schedule peaking at 2e-4 follow RAFT-Stereo /
# RomniStereo practice (docs/training.md, "Choices"). With K GPUs the global batch is 4 K and an epoch
# has 9216 / (4 K) steps (the step count is resolved from `epochs` at the start of the run).
description: "paper 4.2 main training: 30 epochs, batch 4 per GPU, AdamW one-cycle lr 2e-4"
model_preset: paper
train:
  epochs: 30
  batch_size: 4
  lr: 2.0e-4
  weight_decay: 1.0e-5
  ckpt_every: 2000
  val_every: 10000
  num_workers: 4
