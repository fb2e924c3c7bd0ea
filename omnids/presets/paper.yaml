# OmniDS as in the paper (shared/paper/omnids-paper.tex, sections 3 and 4.2): four 768x800 fisheyes,
# output on the legacy 160x640 ERP (inner loop at 80x320), 96 sweep spheres -> N = 192.
# Every value is stated explicitly (they equal the dataclass defaults of omnids/config.py).
# Where the paper is silent the value follows RomniStereo / RAFT-Stereo: see docs/model.md.
version: 2                       # config schema (omnids/config.py CONFIG_VERSION)
model:
  encoder: dual                  # CNN + frozen DINOv3; 'student' = distilled MobileNetV2 (paper 3.6)
  input:
    image_scale: 1.0             # 768x800 for the omnimvs-urban rig
    use_rgb: false               # grey input, spec 7.3 normalisation
  erp:
    grid: legacy                 # 160x640, +-45 deg (spec 4.4)
    inner_downsample: 2          # refinement at 80x320; convex upsampling x2
    seam: circular               # convolutions / convex upsampling wrap at the 0/360 deg seam
  cnn:
    channels: 32                 # "32-channel features at 1/2 input resolution"
    norm: batch
  dino:
    model_name: vit_small_patch16_dinov3
    weights: null                # pass model.dino.weights=PATH (Meta .pth or timm safetensors)
    depth: null                  # all 12 blocks
    input_scale: 1.0             # 768x800 is already a multiple of 16 -> 48x50 tokens
    out_channels: 32             # projection head to 32 channels at 1/16
    head_hidden: 128
    layer: -1
    input_norm: imagenet         # RGB in [0, 1] (grey replicated), ImageNet mean/std
  student:
    backbone: mobilenetv2_100
    decoder_channels: [96, 64, 48, 32]
  similarity:
    features: cnn
    sweep_stride: 2              # 96 spheres at the even indices of 192 (spec 6.2)
    reference_cameras: null      # automatic: every other camera by azimuth -> [0, 2] (cameras 1 and 3)
    target_cameras: null         # the others -> [1, 3] (cameras 2 and 4) on the four-camera rig
    blend: everywhere            # RomniStereo: the learned member weight acts on every voxel
    blend_hidden: 32
    correlation: true
    spatial_aggregation: true
    aggregator_layers: 3
    aggregator_channels: 16
    consensus: true
    groups: 8                    # "8-group correlation"
    variance: group
    unet_channels: [16, 32, 48]
    norm3d: batch
    pyramid_levels: 4            # "4-level pyramids"
    radius: 4                    # "lookup radius of 4 -> 36-dimensional feature vectors"
    lookup: reference            # level l read at x / 2^l (RAFT-Stereo / RomniStereo)
  context:
    use_cnn: true
    use_dino: true
    deformable: true
    view_weight_mode: concat     # paper eq. 1
    view_weight_hidden: 64
    heads: 4                     # "4 heads and 4 sampling points each"
    points: 4
    depth_encoding_frequencies: 8
    bias_hidden: 16
    offset_init_px: 1.0
  update:
    iters: 12
    hidden_dim: 64
    motion_dim: 128
    head_hidden: 128
    mask_hidden: 128
    init_index: null             # midpoint: 48 of 96
loss:
  gamma: 0.9                     # paper eq. 8
  gamma_reference_iters: null
  distill_lambda_cnn: 1.0        # paper 3.6
  distill_lambda_dino: 10.0
