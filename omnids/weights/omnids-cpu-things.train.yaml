# The things-only CPU OmniDS (omnids/weights/omnids-cpu-things.pt; docs/results.md, block 1), the start of the shipped model.
# Row (b) of the paper's Table 3: CNN-only context. No DINOv3 weights can be downloaded here, and a
# randomly initialised frozen ViT would only add noise, so the DINO stream is not built at all.
# Trained on `rigsim render --scene things --scale 0.25` data (192x200 images): image_scale 0.5 feeds
# 96x100 images; the output ERP is 40x160 (inner 20x80) and is resampled to 160x640 for scoring.
base: tiny
model:
  input: {image_scale: 0.5}
  erp: {grid: "40x160@45"}
  cnn: {channels: 16}
  dino: {out_channels: 16, head_hidden: 16}
  student: {decoder_channels: [32, 24, 16, 16]}
  similarity: {groups: 8, blend_hidden: 16, aggregator_channels: 8, unet_channels: [8, 16, 16]}
  context: {use_dino: false, deformable: false, view_weight_hidden: 32}
  update: {iters: 4, hidden_dim: 32, motion_dim: 32, head_hidden: 32, mask_hidden: 32}
train:
  batch_size: 2
  lr: 5.0e-4
  ckpt_every: 50
  val_every: 200
