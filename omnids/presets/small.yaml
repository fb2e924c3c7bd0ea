# CPU-sized OmniDS: images at 1/4 (192x200 for the omnimvs-urban rig), output ERP 80x320 (inner 40x160),
# half the channels, 6 iterations. The DINOv3 stream is the real ViT-S/16 with all its blocks.
# Keys not given here take the paper values (omnids/config.py defaults = presets/paper.yaml).
model:
  input: {image_scale: 0.25}
  erp: {grid: "80x320@45"}
  cnn: {channels: 16}
  dino: {out_channels: 16, head_hidden: 64}
  student: {decoder_channels: [48, 32, 24, 16]}
  similarity: {blend_hidden: 16, aggregator_channels: 8, unet_channels: [8, 16, 24]}
  context: {view_weight_hidden: 32, bias_hidden: 8}
  update: {iters: 6, hidden_dim: 32, motion_dim: 64, head_hidden: 64, mask_hidden: 64}
