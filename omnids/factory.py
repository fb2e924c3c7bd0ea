"""The only place that turns an OmniDS config into modules: `build_model(cfg, rig_config)`.

The model is built for one rig (a rigsim RigConfig, scaled by cfg.model.input.image_scale) and one
output ERP grid; sweep grids and ERP rays are computed here from the contract, once.
"""

from __future__ import annotations

import dataclasses

from torch import nn

from rigsim import ErpGrid, RigConfig

from .config import ModelConfig, OmniDSConfig, OmniDSConfigError, config_from_dict, config_to_dict
from .models.context import ContextFusion, DeformableViewAttention, ErpProjector, ViewWeighting
from .models.dino import DinoBackbone, DinoStream, dino_input_geometry, patch_size_of
from .models.encoders import DualStreamEncoder, ResidualCNN
from .models.geometry import interleaved_camera_sets
from .models.network import OmniDS
from .models.student import StudentEncoder
from .models.update import UpdateBlock
from .models.volumes import (
    CameraBlend,
    ConsensusVolume,
    CorrelationVolume,
    FeatureSweep,
    SpatialAggregator,
    UNet3D,
)


def _model_cfg(cfg: OmniDSConfig | ModelConfig) -> ModelConfig:
    return cfg.model if isinstance(cfg, OmniDSConfig) else cfg


def scaled_rig_config(cfg: OmniDSConfig | ModelConfig, rig_config: RigConfig) -> RigConfig:
    """The rig the network is built for: every camera resampled by input.image_scale."""
    s = _model_cfg(cfg).input.image_scale
    return rig_config if s == 1.0 else rig_config.scaled(s)


class RigMismatchError(OmniDSConfigError):
    """The model config (a preset, or a checkpoint's stored config) does not fit the rig it is built for."""


def _image_hw(rig_config: RigConfig) -> tuple[int, int]:
    sizes = {tuple(e.camera.image_size) for e in rig_config.cameras}
    if len(sizes) != 1:
        raise RigMismatchError(
            f"OmniDS needs the same image size for every camera (one shared encoder batch), got {sorted(sizes)}"
        )
    return sizes.pop()


def camera_sets(cfg: OmniDSConfig | ModelConfig, rig) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """The reference and target camera sets of the correlation profile for `rig` (a rigsim Rig): the
    configured ones (checked against the camera count) or, when null, `interleaved_camera_sets`."""
    sim = _model_cfg(cfg).similarity
    n_cam = rig.num_cameras
    if sim.reference_cameras is None:
        return interleaved_camera_sets(rig)
    for name in ("reference_cameras", "target_cameras"):
        if any(k >= n_cam for k in getattr(sim, name)):
            raise RigMismatchError(
                f"config key 'model.similarity.{name}' = {list(getattr(sim, name))}: the rig has only "
                f"{n_cam} cameras (0-based indices); set both to null for the automatic sets "
                "(docs/model.md, N cameras)"
            )
    return tuple(sim.reference_cameras), tuple(sim.target_cameras)


def build_student_encoder(cfg: OmniDSConfig | ModelConfig, rig_config: RigConfig) -> StudentEncoder:
    """The distilled MobileNetV2 encoder with the teacher's output shapes for this rig."""
    m = _model_cfg(cfg)
    rc = scaled_rig_config(m, rig_config)
    image_hw = _image_hw(rc)
    return StudentEncoder(
        in_channels=3 if m.input.use_rgb else 1,
        out_channels=m.cnn.channels,
        image_hw=image_hw,
        dino_grid=dino_input_geometry(image_hw, patch_size_of(m.dino.model_name), m.dino.input_scale),
        backbone=m.student.backbone,
        decoder_channels=m.student.decoder_channels,
    )


def build_encoder(cfg: OmniDSConfig | ModelConfig, rig_config: RigConfig) -> DualStreamEncoder | StudentEncoder:
    m = _model_cfg(cfg)
    if m.encoder == "student":
        return build_student_encoder(m, rig_config)
    image_hw = _image_hw(scaled_rig_config(m, rig_config))
    cnn = (
        ResidualCNN(in_channels=3 if m.input.use_rgb else 1, channels=m.cnn.channels, norm=m.cnn.norm)
        if m.needs_cnn
        else None
    )
    dino = None
    if m.needs_dino:
        backbone = DinoBackbone(
            model_name=m.dino.model_name,
            image_hw=image_hw,
            weights=m.dino.weights,
            depth=m.dino.depth,
            input_scale=m.dino.input_scale,
            layer=m.dino.layer,
            input_norm=m.dino.input_norm,
        )
        dino = DinoStream(backbone=backbone, out_channels=m.dino.out_channels, head_hidden=m.dino.head_hidden)
    return DualStreamEncoder(cnn=cnn, dino=dino, image_hw=image_hw)


def build_model(
    cfg: OmniDSConfig | ModelConfig, rig_config: RigConfig, encoder: DualStreamEncoder | StudentEncoder | None = None
) -> OmniDS:
    """OmniDS for `rig_config` (e.g. rigsim.load_rig('omnimvs-urban')) as configured by `cfg`.

    `encoder` replaces the configured one (used to plug an already-built encoder, e.g. a trained student).
    """
    full = cfg if isinstance(cfg, OmniDSConfig) else OmniDSConfig(preset="custom", model=cfg)
    m = full.model
    rc = scaled_rig_config(m, rig_config)
    rig, index = rc.rig, rc.index
    n_cam = rig.num_cameras
    image_hw = _image_hw(rc)
    sim, ctx, upd = m.similarity, m.context, m.update
    reference_cameras, target_cameras = camera_sets(m, rig)
    seam = m.erp.seam

    output_erp = ErpGrid.parse(m.erp.grid)
    inner_erp = output_erp.downsampled(m.erp.inner_downsample)
    encoder = build_encoder(m, rig_config) if encoder is None else encoder

    # -- similarity volumes --------------------------------------------------------------------------
    swept_grid = encoder.cnn_grid if sim.features == "cnn" else encoder.dino_grid
    swept_width = encoder.cnn_channels if sim.features == "cnn" else encoder.dino_channels
    if swept_grid is None:
        raise ValueError(f"model.similarity.features = {sim.features!r} but the encoder has no such stream")
    sweep = FeatureSweep(rig=rig, erp=inner_erp, index=index, stride=sim.sweep_stride, feature_grid=swept_grid)
    correlation = None
    if sim.correlation:
        correlation = CorrelationVolume(
            reference=CameraBlend(
                cameras=reference_cameras, channels=swept_width, hidden=sim.blend_hidden, mode=sim.blend
            ),
            target=CameraBlend(cameras=target_cameras, channels=swept_width, hidden=sim.blend_hidden, mode=sim.blend),
            aggregator=SpatialAggregator(layers=sim.aggregator_layers, channels=sim.aggregator_channels, seam=seam)
            if sim.spatial_aggregation
            else None,
        )
    consensus = None
    if sim.consensus:
        in_ch = 2 * sim.groups + 1 if sim.variance == "group" else sim.groups + swept_width + 1
        consensus = ConsensusVolume(
            channels=swept_width,
            groups=sim.groups,
            variance=sim.variance,
            unet=UNet3D(in_channels=in_ch, channels=sim.unet_channels, norm=sim.norm3d, seam=seam),
        )

    # -- context ------------------------------------------------------------------------------------
    projector = ErpProjector(rig=rig, erp=inner_erp, index=index, stride=sim.sweep_stride, image_hw=image_hw)
    cnn_w = (
        ViewWeighting(
            channels=encoder.cnn_channels, num_views=n_cam, hidden=ctx.view_weight_hidden, mode=ctx.view_weight_mode
        )
        if ctx.use_cnn
        else None
    )
    dino_att = dino_w = None
    if ctx.use_dino and ctx.deformable:
        dino_att = DeformableViewAttention(
            channels=encoder.dino_channels,
            num_views=n_cam,
            erp_hw=inner_erp.shape,
            heads=ctx.heads,
            points=ctx.points,
            depth_frequencies=ctx.depth_encoding_frequencies,
            bias_hidden=ctx.bias_hidden,
            offset_init_px=ctx.offset_init_px,
        )
    elif ctx.use_dino:
        dino_w = ViewWeighting(
            channels=encoder.dino_channels, num_views=n_cam, hidden=ctx.view_weight_hidden, mode=ctx.view_weight_mode
        )
    context_dim = encoder.dino_channels if ctx.use_dino else encoder.cnn_channels
    fuse = nn.Conv2d(2 * context_dim, context_dim, 1) if (ctx.use_cnn and ctx.use_dino) else None
    context = ContextFusion(
        projector=projector,
        cnn_grid=encoder.cnn_grid,
        dino_grid=encoder.dino_grid,
        cnn_weighting=cnn_w,
        dino_attention=dino_att,
        dino_weighting=dino_w,
        fuse=fuse,
    )

    # -- refinement -----------------------------------------------------------------------------------
    num_volumes = int(sim.correlation) + int(sim.consensus)
    update = UpdateBlock(
        lookup_channels=num_volumes * sim.pyramid_levels * (2 * sim.radius + 1),
        context_dim=context_dim,
        hidden_dim=upd.hidden_dim,
        motion_dim=upd.motion_dim,
        head_hidden=upd.head_hidden,
        mask_hidden=upd.mask_hidden,
        upsample=m.erp.inner_downsample,
        seam=seam,
    )
    state_conv = nn.Conv2d(context_dim, upd.hidden_dim, 1)
    num_spheres = sweep.num_spheres
    init_index = num_spheres / 2 if upd.init_index is None else upd.init_index

    return OmniDS(
        encoder=encoder,
        sweep=sweep,
        similarity_stream=sim.features,
        correlation=correlation,
        consensus=consensus,
        context=context,
        state_conv=state_conv,
        update=update,
        index=index,
        output_erp=output_erp,
        inner_erp=inner_erp,
        num_cameras=n_cam,
        image_hw=image_hw,
        in_channels=3 if m.input.use_rgb else 1,
        levels=sim.pyramid_levels,
        radius=sim.radius,
        iters=upd.iters,
        init_index=init_index,
        lookup=sim.lookup,
        seam=seam,
        config=config_to_dict(full),
    )


def student_from_teacher(teacher: OmniDS, student: StudentEncoder, rig_config: RigConfig) -> OmniDS:
    """The distilled model: `student` in place of both streams, every other weight copied from `teacher`
    (paper 3.6: after distillation the student replaces the teachers and the model is fine-tuned)."""
    cfg = config_from_dict(teacher.config, "teacher.config")
    cfg = dataclasses.replace(cfg, model=dataclasses.replace(cfg.model, encoder="student"))
    model = build_model(cfg, rig_config, encoder=student)
    rest = {k: v for k, v in teacher.state_dict().items() if not k.startswith("encoder.")}
    result = model.load_state_dict(rest, strict=False)
    missing = [k for k in result.missing_keys if not k.startswith("encoder.")]
    if missing or result.unexpected_keys:
        raise ValueError(
            f"student_from_teacher: teacher and student networks differ outside the encoder: "
            f"missing {missing[:4]}, unexpected {result.unexpected_keys[:4]}"
        )
    return model
