# Training recipe `sunny-ablation`: the protocol of the paper's ablations (section 4.4, Tables 3 and 4):
# every variant is trained for 30 epochs under one training protocol on Sunny and evaluated on the Sunny
# test split with the same inverse-index metrics. The paper does not say whether "on the Sunny dataset"
# means trained on Sunny or trained on OmniThings and scored on Sunny; we train on Sunny's training split
# (docs/training.md). One command per table row:
#   omnids train --config sunny-ablation --variant t3b --data SUNNY --val SUNNY --out runs/ablation-t3b
# The variants are the switches of docs/model.md ("Ablations as switches"); t3f = t4c = the full model.
description: "paper 4.4 ablations (Tables 3-4): 30 epochs on Sunny per variant (--variant t3a..t3f, t4a..t4c)"
model_preset: paper
base: paper
variants:
  t3a: [model.similarity.features=dino, model.context.use_cnn=false, model.similarity.consensus=false,
        model.context.deformable=false]
  t3b: [model.context.use_dino=false, model.context.deformable=false, model.similarity.consensus=false]
  t3c: [model.context.use_cnn=false, model.context.deformable=false, model.similarity.consensus=false]
  t3d: [model.similarity.consensus=false, model.context.deformable=false]
  t3e: [model.context.deformable=false]
  t3f: []
  t4a: [model.similarity.spatial_aggregation=false, model.similarity.consensus=false]
  t4b: [model.similarity.consensus=false]
  t4c: []
