"""Typed render settings: `RenderSettings`, `GroundTruthSettings` and `PixelFilter` are built from plain mappings
by `omnicore.typed` with `to_plain` as the inverse; bad values raise a `UserError` naming the field."""

from __future__ import annotations

import pytest

from omnicore.errors import UserError
from omnicore.typed import from_mapping, to_plain
from rigsim.erp import ERP_PRESETS, ErpGrid
from rigsim.render.errors import RenderSettingsError
from rigsim.render.frame import RenderSettings, render_settings_from_plain
from rigsim.render.groundtruth import GroundTruthSettings
from rigsim.render.sensor import PixelFilter

SETTINGS = [
    RenderSettings(),
    RenderSettings(spp=7, max_depth=3, rr_depth=2, denoise="none", blackout_invalid=True, use_analytic=False),
    RenderSettings(
        spp=1 << 16,
        pixel_filter=PixelFilter("gaussian", 0.4),
        gt=GroundTruthSettings(ErpGrid(40, 80, 45.0), visibility_range_tol=0.01, thin_width_px=2, fisheye_maps=False),
    ),
]


@pytest.mark.parametrize("settings", SETTINGS, ids=range(len(SETTINGS)))
def test_render_settings_round_trip_through_the_plain_mapping(settings):
    plain = settings.to_dict()
    assert plain == to_plain(settings)
    assert render_settings_from_plain(plain) == settings
    assert from_mapping(RenderSettings, plain) == settings
    assert from_mapping(GroundTruthSettings, plain["gt"]) == settings.gt
    assert from_mapping(PixelFilter, plain["pixel_filter"]) == settings.pixel_filter
    # the recorded form (config.yaml rigsim.render, frame records) carries the variant too, which is not a setting
    assert render_settings_from_plain({**plain, "variant": "llvm_ad_rgb"}) == settings


def test_partial_mappings_take_the_defaults_at_every_level():
    s = render_settings_from_plain({"spp": 4, "gt": {"thin_width_px": 8}, "pixel_filter": {"kind": "gaussian"}})
    assert s == RenderSettings(
        spp=4, pixel_filter=PixelFilter("gaussian"), gt=GroundTruthSettings(ERP_PRESETS["full"], thin_width_px=8)
    )
    assert render_settings_from_plain({}).denoise == "oidn"  # denoising is on by default


@pytest.mark.parametrize(
    "build, field",
    [
        (lambda: RenderSettings(spp=0), "spp"),
        (lambda: RenderSettings(spp=70000), "spp"),
        (lambda: RenderSettings(max_depth=0), "max_depth"),
        (lambda: RenderSettings(rr_depth=0), "rr_depth"),
        (lambda: RenderSettings(denoise="nlmeans"), "denoise"),
        (lambda: PixelFilter("lanczos"), "kind"),
        (lambda: PixelFilter("gaussian", 0.05), "sigma_px"),
        (lambda: GroundTruthSettings(ERP_PRESETS["full"], visibility_range_tol=0.7), "visibility_range_tol"),
        (lambda: GroundTruthSettings(ERP_PRESETS["full"], thin_width_px=1), "thin_width_px"),
    ],
)
def test_range_checks_raise_a_user_error_naming_the_field(build, field):
    with pytest.raises(RenderSettingsError, match=f"field '{field}': expected") as info:
        build()
    assert isinstance(info.value, UserError) and isinstance(info.value, ValueError)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize(
    "data, key",
    [
        ({"spp": 0}, "rigsim.render"),
        ({"spp": 1.5}, "rigsim.render.spp"),
        ({"denoise": "nlm"}, "rigsim.render.denoise"),
        ({"pixel_filter": {"kind": "lanczos"}}, "rigsim.render.pixel_filter.kind"),
        ({"pixel_filter": {"kind": "gaussian", "sigma_px": 9.0}}, "rigsim.render.pixel_filter"),
        ({"gt": {"thin_width_px": 1}}, "rigsim.render.gt"),
        ({"gt": {"erp": {"height": 1, "width": 4, "phi_max_deg": 90.0}}}, "rigsim.render.gt.erp"),
        ({"sample_count": 4}, "rigsim.render"),
        ("box", "rigsim.render"),
    ],
)
def test_mappings_that_do_not_fit_name_the_file_and_the_dotted_key(data, key):
    with pytest.raises(RenderSettingsError, match=f"^data/x/config.yaml: .*'{key}'"):
        render_settings_from_plain(data, source="data/x/config.yaml", prefix="rigsim.render")


def test_records_written_before_the_typed_settings_are_read_as_not_denoised():
    old = {
        "spp": 4,
        "max_depth": 8,
        "rr_depth": 5,
        "pixel_filter": "gaussian(sigma=0.4px)",
        "blackout_invalid": False,
        "use_analytic": True,
        "gt_erp": {"height": 160, "width": 640, "phi_max_deg": 45.0},
        "visibility_range_tol": 0.002,
        "thin_width_px": 4,
        "fisheye_maps": False,
        "variant": "llvm_ad_rgb",
    }
    s = render_settings_from_plain(old)
    assert s == RenderSettings(
        spp=4,
        pixel_filter=PixelFilter("gaussian", 0.4),
        denoise="none",
        gt=GroundTruthSettings(ERP_PRESETS["legacy"], visibility_range_tol=0.002, fisheye_maps=False),
    )
    assert render_settings_from_plain({**old, "pixel_filter": "box"}).pixel_filter == PixelFilter("box")


def test_pixel_filter_cli_form():
    assert PixelFilter.parse("gaussian:0.3") == PixelFilter("gaussian", 0.3)
    assert PixelFilter.parse("gaussian") == PixelFilter("gaussian", 0.5)
    with pytest.raises(RenderSettingsError, match="bad pixel filter 'gaussian:x'"):
        PixelFilter.parse("gaussian:x")
