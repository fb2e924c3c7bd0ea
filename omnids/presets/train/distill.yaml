# Training preset `distill` (used by `omnids distill`): the student encoder learns the frozen teacher's
# features (paper 3.6, eq. 9): AdamW, lr 5e-4, weight decay 1e-5, 1 epoch on OmniThings. The paper also
# says (4.2) that distillation runs 15 epochs; we follow the method section's explicit "1 epoch" and keep
# the other reading one override away: `omnids distill ... train.epochs=15` (docs/training.md).
# Batch 1 (the paper does not say); the model is the teacher's, this file only sets the schedule.
description: "paper 3.6 feature distillation: 1 epoch, AdamW lr 5e-4, wd 1e-5"
train:
  epochs: 1
  batch_size: 1
  lr: 5.0e-4
  weight_decay: 1.0e-5
  ckpt_every: 200
