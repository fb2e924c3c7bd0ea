# Training recipe `paper-finetune`: paper Tables 1-2, second block ("fine-tuned on OmniHouse and
# Sunny"). The distilled student replaces both teachers (paper 3.6) and the whole model is fine-tuned end
# to end for 15 epochs (3.6 and 4.2) on a mix of OmniHouse and Sunny. The model comes from --init (the
# student's model.pt from `omnids distill`), so this recipe has no model section:
#   omnids train --config paper-finetune --init runs/student/model.pt --data OMNIHOUSE SUNNY \
#       --weights 2048 700 --val SUNNY --out runs/paper-finetune
# The paper gives no fine-tuning learning rate or batch: RomniStereo fine-tunes on OmniHouse + Sunny with
# its train.py defaults, batch 1 (inherited from `paper`) and lr 5e-4, and so does this recipe
# (docs/model.md, "Fidelity decisions"); an epoch is one pass over the frames of all --data folders together.
description: "paper 3.6/4.2 fine-tuning of the distilled model on OmniHouse + Sunny: 15 epochs"
requires_init: true
base: paper
train:
  epochs: 15
  lr: 5.0e-4
