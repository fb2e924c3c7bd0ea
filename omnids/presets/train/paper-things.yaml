# Training recipe `paper-things`: paper Tables 1-2, first block ("trained on OmniThings only").
# The schedule of the `paper` preset (30 epochs) on the paper model, trained on OmniThings and
# validated on its test split:
#   omnids train --config paper-things --data OMNITHINGS --val OMNITHINGS --out runs/paper-things \
#       --dino-weights DINOV3_VITS16.pth
# Then `omnids distill --config distill --teacher runs/paper-things/model.pt --data OMNITHINGS ...` and
# `omnids train --config paper-finetune --init STUDENT/model.pt ...` give the second block.
description: "paper main training on OmniThings (Tables 1-2, first block)"
model_preset: paper
base: paper
