"""config.yaml: lossless round trips of both reference configs, presets, malformed configs."""

from __future__ import annotations

import copy
import dataclasses
import math
import re

import numpy as np
import pytest
import yaml

from rigsim import ConfigError, EquidistantCamera, equidistant_ring, load_rig, read_config, write_config
from rigsim.config import dump_config, parse_config


@pytest.mark.parametrize("name", ["sunny", "itbt"])
def test_reference_configs_roundtrip_losslessly(name, sunny_config_path, itbt_config_path, tmp_path):
    src = sunny_config_path if name == "sunny" else itbt_config_path
    original = yaml.safe_load(src.read_text())
    cfg = read_config(src)
    write_config(cfg, tmp_path / "config.yaml")
    again = yaml.safe_load((tmp_path / "config.yaml").read_text())
    assert again == original  # every field, with its type (13.0 stays a float, 5 an int)
    assert type(again["cameras"][0]["inv_poly"][0]) is type(original["cameras"][0]["inv_poly"][0])


@pytest.mark.parametrize("name", ["sunny", "itbt", "ring", "back-to-back"])
def test_the_typed_file_is_the_inverse_of_to_plain(name, sunny_config_path, itbt_config_path):
    """config.yaml goes through the one typed mechanism: `ConfigFile` from the mapping, `to_plain` back gives the
    same mapping (keys the file leaves out stay out, keys we do not know are kept), and the RigConfig built from
    it turns back into the same file."""
    from omnicore.typed import from_mapping, to_plain
    from rigsim.config import ConfigFile, config_file, rig_config
    from rigsim.rigdesign import back_to_back

    if name in ("sunny", "itbt"):
        raw = yaml.safe_load((sunny_config_path if name == "sunny" else itbt_config_path).read_text())
    else:
        made = equidistant_ring(image_size=(64, 64)) if name == "ring" else back_to_back(image_size=(64, 64))
        raw = yaml.safe_load(dump_config(made))
    raw["cameras"][1]["vendor_serial"] = "A-17"  # keys other tools add, at every level
    raw["dataset"]["split"] = {"train": [1, 2]}
    raw["config"]["num_invdepth"] = 96
    raw["calibration_tool"] = {"name": "kalibr", "rms_px": 0.21}
    typed_file = from_mapping(ConfigFile, raw, source="config.yaml")
    assert to_plain(typed_file) == raw
    assert "gt_depth_fmt" not in to_plain(typed_file)["dataset"] and "rigsim" not in to_plain(typed_file)
    cfg = rig_config(typed_file, "config.yaml")
    assert (
        cfg.cameras[1].extra == {"vendor_serial": "A-17"} and cfg.extra_sections["calibration_tool"]["rms_px"] == 0.21
    )
    assert to_plain(config_file(cfg)) == raw
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.min_depth_m = 2.0  # type: ignore[misc]


def test_sunny_header_is_kept(sunny_config_path, tmp_path):
    write_config(read_config(sunny_config_path), tmp_path / "c.yaml")
    assert (tmp_path / "c.yaml").read_text().startswith("# sunny/config.yaml")


def test_presets_equal_the_reference_files(sunny_config_path, itbt_config_path):
    assert yaml.safe_load(dump_config(load_rig("omnimvs-urban"))) == yaml.safe_load(sunny_config_path.read_text())
    assert yaml.safe_load(dump_config(load_rig("itbt"))) == yaml.safe_load(itbt_config_path.read_text())
    itbt = load_rig("itbt")
    assert itbt.min_depth_m == 0.5 and itbt.cameras[0].camera.image_size == (1532, 1600)
    assert 0.2 < itbt.rig.radius_m() < 0.22


def test_floats_always_have_a_decimal_point(tmp_path):
    """Spec 2.7: '1e-05' would be read back by PyYAML as a string."""
    cfg = load_rig("omnimvs-urban")
    pose = type(cfg.cameras[0].pose).from_vector([1e-5, 0, 0, 1e-20, 0, 0.6])
    cfg = dataclasses.replace(cfg, cameras=(dataclasses.replace(cfg.cameras[0], pose=pose), *cfg.cameras[1:]))
    text = dump_config(cfg)
    assert "1.0e-05" in text and "1.0e-20" in text
    back = parse_config(yaml.safe_load(text))
    assert back.cameras[0].pose.rotvec[0] == 1e-5


def test_equidistant_ring_preset(tmp_path):
    cfg = equidistant_ring(radius_m=0.3, num_cameras=6)
    assert len(cfg.cameras) == 6
    np.testing.assert_allclose(np.linalg.norm(cfg.rig.centres_m(), axis=1), 0.3)
    # camera 1 looks to the front, camera 2 (of 4) to the right: spec 4.2
    four = load_rig("equidistant-220")
    axes = np.stack([p.rotation[:, 2] for p in four.rig.poses])
    np.testing.assert_allclose(axes, [[0, 0, 1], [1, 0, 0], [0, 0, -1], [-1, 0, 0]], atol=1e-12)
    np.testing.assert_allclose(four.rig.centres_m(), [[0, 0, 0.6], [0.6, 0, 0], [0, 0, -0.6], [-0.6, 0, 0]], atol=1e-12)
    # the 220-degree circle fits inside the image
    cam = four.cameras[0].camera
    assert isinstance(cam, EquidistantCamera) and cam.focal_px * math.radians(110) < cam.height / 2


def test_non_ocam_rig_roundtrips_and_carries_ocam_for_the_loaders(tmp_path):
    cfg = equidistant_ring(image_size=(192, 200))
    write_config(cfg, tmp_path / "config.yaml")
    raw = yaml.safe_load((tmp_path / "config.yaml").read_text())
    cam0 = raw["cameras"][0]
    assert cam0["model"] == "equidistant" and "params" in cam0
    assert cam0["poly"][0] == len(cam0["poly"]) - 1  # OCam fields for the reference loaders
    back = read_config(tmp_path / "config.yaml")
    assert back.cameras[0].camera == cfg.cameras[0].camera
    # the OCam compatibility camera agrees with the exact model
    ocam = back.cameras[0].ocam_compat
    grid = ocam.pixel_grid()[::5, ::5]
    rays, valid = ocam.pixel_to_ray(grid)
    pix, _ = back.cameras[0].camera.ray_to_pixel(rays)
    assert np.abs(pix - grid)[valid].max() < 0.01


def _mutate(src, fn):
    data = yaml.safe_load(src.read_text())
    fn(data)
    return data


MALFORMED = [
    (lambda d: d.pop("cameras"), "missing config key(s) ['cameras']"),
    (lambda d: d["config"].pop("omnimvs_sweep_min_depth"), "config.omnimvs_sweep_min_depth"),
    (lambda d: d["config"].update(omnimvs_sweep_min_depth="1e-5"), "decimal point"),
    (lambda d: d["config"].update(omnimvs_sweep_min_depth=-1.0), "positive distance"),
    (lambda d: d["cameras"][1].update(poly=[5, -190.0, 0.0]), "cameras[1].poly"),
    (lambda d: d["cameras"][2].update(pose=[0, 0, 0]), "cameras[2].pose': expected a list of 6 numbers"),
    (lambda d: d["cameras"][0].update(image_size=[768.5, 800]), "cameras[0].image_size"),
    (lambda d: d["cameras"][0].update(max_fov=400.0), "cameras[0].max_fov"),
    (lambda d: d["cameras"][3].pop("center"), "cameras[3].center"),
    (lambda d: d["cameras"][0].update(model="pinhole"), "cameras[0].model"),
    (lambda d: d["dataset"].update(img_fmt="cam%d.png"), "dataset.img_fmt"),
    (lambda d: d["dataset"].update(end="3"), "dataset.end"),
    (lambda d: d.update(cameras=d["cameras"][:1]), "at least 2 camera"),
    (lambda d: d["cameras"][0]["inv_poly"].__setitem__(3, "x"), "cameras[0].inv_poly[3]"),
]


@pytest.mark.parametrize("mutate, message", MALFORMED)
def test_malformed_configs_name_the_field(mutate, message, sunny_config_path, tmp_path):
    data = _mutate(sunny_config_path, mutate)
    bad = tmp_path / "config.yaml"
    bad.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError) as err:
        read_config(bad)
    assert message in str(err.value)
    assert str(bad) in str(err.value)


def test_unreadable_and_non_yaml(tmp_path):
    with pytest.raises(ConfigError, match="cannot read"):
        read_config(tmp_path / "nope.yaml")
    (tmp_path / "x.yaml").write_text("config: [unclosed")
    with pytest.raises(ConfigError, match="not valid YAML"):
        read_config(tmp_path / "x.yaml")


def test_write_is_atomic(tmp_path, sunny_config_path, monkeypatch):
    """A failure while writing leaves the previous file intact and no temporary file behind."""
    cfg = read_config(sunny_config_path)
    target = tmp_path / "config.yaml"
    target.write_text("previous")
    import rigsim.config as rc

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(rc.os, "fsync", boom)
    with pytest.raises(OSError):
        write_config(cfg, target)
    assert target.read_text() == "previous"
    assert [p.name for p in tmp_path.iterdir()] == ["config.yaml"]


def test_scaled_config(sunny_config_path):
    cfg = read_config(sunny_config_path).scaled(0.25)
    assert cfg.cameras[0].camera.image_size == (192, 200)
    assert copy.deepcopy(cfg).cameras[0].camera.center_rc == (95.375, 99.375)  # 0.25 * (383 + 0.5) - 0.5


def test_implausible_rigs_are_warned_about_not_refused():
    """rig_warnings: duplicate ids and mask names, coincident centres, optical axis outside the image, a
    camera that sees nothing, start after end; a plausible rig gets none."""
    import dataclasses

    from rigsim.rig import Pose
    from rigsim.riginfo import rig_warnings

    good = equidistant_ring(image_size=(32, 32))
    assert rig_warnings(good) == []
    cams = list(good.cameras)
    cams[1] = dataclasses.replace(cams[1], cam_id=1, invalid_mask="mask1.png")
    cams[2] = dataclasses.replace(cams[2], pose=cams[1].pose)
    cam0 = cams[0].camera
    cams[0] = dataclasses.replace(cams[0], camera=dataclasses.replace(cam0, principal_point=(400.0, 15.5)))
    blind = EquidistantCamera(image_size=(32, 32), max_fov_deg=0.01, focal_px=1000.0, principal_point=(15.5, 15.5))
    cams[3] = dataclasses.replace(
        cams[3], camera=blind, pose=Pose(rotvec=(0.0, 0.0, 0.0), translation_m=(0.0, 0.0, 5.0))
    )
    bad = dataclasses.replace(good, cameras=cams, dataset={**good.dataset, "start": 9, "end": 3})
    text = "\n".join(rig_warnings(bad, "rig.yaml"))
    for expected in (
        "duplicate camera ids [1]",
        "share ['mask1.png']",
        "'cameras[1].pose', 'cameras[2].pose'",
        "cameras[0]': the optical axis projects",
        "cameras[3]': every pixel is beyond max_fov",
        "start 9 is after end 3",
    ):
        assert expected in text, expected
    assert text.count("rig.yaml:") == 7  # cameras[0] also sees nothing: its circle lies outside the image


def test_overrides_and_scaling_make_new_configs(sunny_config_path):
    cfg = read_config(sunny_config_path)
    before = dump_config(cfg)
    over = cfg.with_overrides(min_depth_m=2.5)
    scaled = cfg.scaled(0.25)
    assert over is not cfg and over.min_depth_m == 2.5 and cfg.min_depth_m == 1.65
    assert scaled.dataset is not cfg.dataset and scaled.cameras[0] is not cfg.cameras[0]
    assert dump_config(cfg) == before  # the loaded config is never changed
    assert cfg.with_overrides() is cfg
    with pytest.raises(ConfigError, match="--min-depth"):
        cfg.with_overrides(min_depth_m=float("nan"))


def test_the_ocam_refit_is_cached():
    cam = equidistant_ring(image_size=(64, 64)).cameras[0].camera
    assert cam.to_ocam() is cam.to_ocam()


def test_typed_overrides_read_yaml12_floats():
    """`train.lr=3e-4` is a number (YAML 1.1 alone would read a string); ints, bools and strings stay."""
    from omnicore.typed import parse_override

    assert parse_override("train.lr=3e-4") == (["train", "lr"], 3e-4)
    assert parse_override("a=-2E+3")[1] == -2000.0 and isinstance(parse_override("a=7")[1], int)
    assert parse_override("a=true")[1] is True and parse_override("a=3e")[1] == "3e"


@dataclasses.dataclass(frozen=True)
class _Inner:
    width: int = 4

    def __post_init__(self):
        if self.width <= 0:
            raise ValueError(f"width must be > 0, got {self.width}")


@dataclasses.dataclass(frozen=True)
class _Outer:
    name: str
    inner: _Inner | None = None


def test_typed_from_mapping_names_the_key_in_every_failure():
    """Missing required keys, an optional nested section with a bad value, and a nested __post_init__
    ValueError all become the mechanism's error naming source and key (no TypeError / bare ValueError)."""
    from omnicore.typed import TypedConfigError, from_mapping

    with pytest.raises(TypedConfigError, match=r"f.yaml: missing config key\(s\) \['name'\]"):
        from_mapping(_Outer, {}, source="f.yaml")
    with pytest.raises(TypedConfigError, match=r"f.yaml: config key 'inner.width': expected an integer"):
        from_mapping(_Outer, {"name": "a", "inner": {"width": 1.5}}, source="f.yaml")
    with pytest.raises(TypedConfigError, match=r"f.yaml: config key 'inner': width must be > 0"):
        from_mapping(_Outer, {"name": "a", "inner": {"width": 0}}, source="f.yaml")
    assert from_mapping(_Outer, {"name": "a", "inner": None}) == _Outer("a")


def _every_model_rig():
    from rigsim import Rig
    from rigsim.cameras import (
        DoubleSphereCamera,
        EnhancedUnifiedCamera,
        FovCamera,
        KannalaBrandtCamera,
        MeiCamera,
        UnifiedCamera,
    )

    size, pp = (96, 100), (49.3, 47.6)
    cams = [
        EquidistantCamera(size, 220.0, 25.0, pp),
        KannalaBrandtCamera(size, 200.0, (30.0, 30.2), pp, (0.01, -0.002, 0.0003, 0.0)),
        DoubleSphereCamera(size, 200.0, (25.0, 25.0), pp, xi=-0.2, alpha=0.6),
        UnifiedCamera(size, 220.0, (20.0, 20.0), pp, alpha=0.62),
        EnhancedUnifiedCamera(size, 220.0, (20.0, 20.0), pp, alpha=0.62, beta=1.1),
        MeiCamera(size, 210.0, (40.0, 39.5), pp, xi=1.1, k=(-0.02, 0.004), p=(1e-4, -2e-4)),
        MeiCamera(size, 120.0, (40.0, 39.5), pp, xi=0.0, k=(-0.02, 0.004), p=(1e-4, -2e-4)),
        FovCamera(size, 220.0, (20.0, 20.0), pp, w=0.9),
    ]
    return Rig(tuple(cams), equidistant_ring(num_cameras=len(cams)).rig.poses)


def test_every_camera_model_roundtrips_through_config_yaml(tmp_path):
    """write_config -> read_config gives every model back exactly; params are built by omnicore.typed."""
    from rigsim import RigConfig

    cfg = RigConfig.from_rig(_every_model_rig(), min_depth_m=1.0)
    write_config(cfg, tmp_path / "config.yaml")
    back = read_config(tmp_path / "config.yaml")
    assert [e.camera for e in back.cameras] == [e.camera for e in cfg.cameras]
    assert [e.pose for e in back.cameras] == [e.pose for e in cfg.cameras]
    raw = yaml.safe_load((tmp_path / "config.yaml").read_text())
    assert [c["model"] for c in raw["cameras"]] == [e.camera.model_name for e in cfg.cameras]
    assert all("poly" in c for c in raw["cameras"])  # every one of these lenses has its OCam fit for the loaders


def test_camera_params_are_the_typed_inverse_of_to_plain():
    """params_dict() is to_plain(camera) without image_size / max_fov_deg (and defaulted fields), and
    camera_from_params (omnicore.typed.from_mapping on the model's dataclass) builds the same camera back."""
    from omnicore.typed import to_plain
    from rigsim.cameras import camera_from_params

    for cam in _every_model_rig().cameras:
        plain = to_plain(cam)
        assert {k: v for k, v in plain.items() if k in cam.params_dict()} == cam.params_dict()
        again = camera_from_params(cam.model_name, plain.pop("image_size"), plain.pop("max_fov_deg"), plain)
        assert again == cam


@pytest.mark.parametrize(
    "params, message",
    [
        (
            {"focal_px": [30.0, 30.0], "principal_point": [49.3, 47.6], "k": [0.1]},
            "cameras[1].params.k': expected a list of 4",
        ),
        (
            {"focal_px": [30.0, 30.0], "principal_point": [49.3, 47.6], "kk": [0.1]},
            "unknown config key(s) ['kk'] under 'cameras[1].params'",
        ),
        ({"focal_px": "30", "principal_point": [49.3, 47.6]}, "cameras[1].params.focal_px'"),
        (
            {"focal_px": [30.0, float("nan")], "principal_point": [49.3, 47.6]},
            "cameras[1].params.focal_px': expected finite",
        ),
        ({"focal_px": [30.0, -30.0], "principal_point": [49.3, 47.6]}, "focal_px must be > 0"),
    ],
)
def test_malformed_camera_params_name_the_key(tmp_path, params, message):
    cfg = equidistant_ring(image_size=(96, 100))
    raw = yaml.safe_load(dump_config(cfg))
    raw["cameras"][1].update(model="kannala_brandt", params=params)
    with pytest.raises(ConfigError) as exc:
        parse_config(raw, "rig/config.yaml")
    assert str(exc.value).startswith("rig/config.yaml: ") and message in str(exc.value)


def test_common_name_of_two_patterns_agrees_with_enumeration():
    """`check_distinct_names` intersects the names two patterns produce exactly: every collision found by
    enumerating field values is found, and every reported name is one both patterns produce."""
    import itertools

    from rigsim.config import _common_name, _name_tokens

    patterns = ["cam%d/%04d.png", "cam%d/%d.png", "cam1/%d%d.png", "c%d%d/x.png", "cam%d/%05d.png", "m%d_%d.png"]
    names = ["cam1/0001.png", "cam12/7.png", "cam1/117.png", "m3_7.png", "cam1/00001.png", "c11/x.png", "c1/x.png"]
    values = [*range(13), 111, 1111, 11111]

    def produced(text):
        n = text.replace("%%", "").count("%")
        return {text % v for v in itertools.product(values, repeat=n)} if n else {text}

    def as_regex(text, pattern):
        """What Python's % formatting of non-negative integers gives, as a regular expression."""
        if not pattern:
            return re.compile(re.escape(text))

        def field(m):
            if m.group() == "%%":
                return "%"
            w = int(m.group(1) or 1)
            return "(0|[1-9][0-9]*)" if w == 1 else f"([0-9]{{{w}}}|[1-9][0-9]{{{w},}})"

        out, i = [], 0
        for m in re.finditer(r"%%|%0?(\d*)d", text):
            out += [re.escape(text[i : m.start()]), field(m)]
            i = m.end()
        return re.compile("".join([*out, re.escape(text[i:])]))

    items = [(p, True) for p in patterns] + [(n, False) for n in names]
    for (a, pa), (b, pb) in itertools.combinations(items, 2):
        found = _common_name(_name_tokens(a, pa), _name_tokens(b, pb))
        enumerated = produced(a) & produced(b)
        if enumerated:
            assert found is not None, (a, b, sorted(enumerated)[:3])
        if found is not None:
            assert as_regex(a, pa).fullmatch(found) and as_regex(b, pb).fullmatch(found), (a, b, found)
