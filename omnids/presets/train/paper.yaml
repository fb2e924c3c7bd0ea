# Training preset `paper`: the paper's schedule for the main training (section 4.2, "Training Schedule":
# 30 epochs on OmniThings, 9216 training frames). The paper gives neither the batch size nor the
# learning rate; it trains "as in RomniStereo" (4.1), whose train.py trains at batch 1 with a one-cycle
# AdamW schedule peaking at 5e-4, weight decay 1e-5 (also the paper's stated distillation lr / wd), so this
# recipe does too (docs/model.md, "Fidelity decisions"). With K GPUs the global batch is K and an epoch
# has 9216 / K steps (the step count is resolved from `epochs` at the start of the run).
description: "paper 4.2 main training: 30 epochs, batch 1 per GPU, AdamW one-cycle lr 5e-4 (RomniStereo's train.py)"
model_preset: paper
train:
  epochs: 30
  batch_size: 1
  lr: 5.0e-4
  weight_decay: 1.0e-5
  ckpt_every: 2000
  val_every: 10000
  num_workers: 4
