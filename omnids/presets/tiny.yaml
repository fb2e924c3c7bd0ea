# Test-sized OmniDS for CPU: images at 1/8 (96x100 for the omnimvs-urban rig), output ERP 32x128
# (inner 16x64), 8 channels, 2 iterations; forward + backward in well under a second on 2 cores.
# CPU-ONLY SHORTCUT: the DINOv3 ViT-S/16 keeps only its first block (model.dino.depth = 1).
# Keys not given here take the paper values (omnids/config.py defaults = presets/paper.yaml).
model:
  input: {image_scale: 0.125}
  erp: {grid: "32x128@45"}
  cnn: {channels: 8}
  dino: {depth: 1, out_channels: 8, head_hidden: 16}
  student: {decoder_channels: [16, 16, 8, 8]}
  similarity: {groups: 4, blend_hidden: 8, aggregator_channels: 4, unet_channels: [4, 8, 8]}
  context: {view_weight_hidden: 16, heads: 2, points: 2, depth_encoding_frequencies: 4, bias_hidden: 4}
  update: {iters: 2, hidden_dim: 16, motion_dim: 16, head_hidden: 16, mask_hidden: 16}
