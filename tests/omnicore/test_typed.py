"""The one YAML loader (bounded: alias bombs, deep nesting, huge texts) and the typed-config messages."""

from __future__ import annotations

import dataclasses

import pytest
import yaml
from _hostile import yaml_bomb, yaml_bomb_value

from omnicore import typed
from omnicore.errors import MAX_SHOWN_CHARS, UserError, show
from omnicore.typed import YamlLimitError, safe_load_yaml


def test_plain_yaml_and_aliases_that_stay_small_still_load():
    text = "base: &b {lr: 1e-4, steps: 10}\nrun: *b\nlist: [1, 2.5, .inf, null, true]\n"
    data = safe_load_yaml(text)
    assert data["run"] == {"lr": 1e-4, "steps": 10} and data["list"][:2] == [1, 2.5]
    assert safe_load_yaml("merged:\n  <<: {a: 1}\n  b: 2\n") == {"merged": {"a": 1, "b": 2}}
    assert safe_load_yaml("") is None


def test_yaml11_mode_reads_numbers_as_yaml_safe_load():
    text = "a: 1e-5\nb: 1.0e-05\nc: 0x10\n"
    assert safe_load_yaml(text, yaml12=False) == yaml.safe_load(text)
    assert safe_load_yaml(text)["a"] == 1e-5


@pytest.mark.parametrize("levels", [4, 9, 20])
def test_alias_bomb_is_refused_while_parsing(levels):
    # 9 levels: 387 million strings; 20: 1.2e19. Neither is ever built: the count comes from the parser's events.
    with pytest.raises(YamlLimitError, match="alias") as info:
        safe_load_yaml(yaml_bomb(levels), max_nodes=5000)
    assert isinstance(info.value, yaml.YAMLError) and isinstance(info.value, UserError)
    assert len(str(info.value)) < 200


def test_bomb_in_a_flow_value():
    with pytest.raises(YamlLimitError, match="alias"):
        safe_load_yaml(yaml_bomb_value())


def test_node_limit_counts_expanded_values():
    text = "a: &a [1, 2, 3, 4]\nb: [*a, *a, *a]\n"  # root + 2 keys + 5 + (1 + 3 * 5) = 24 values expanded
    assert safe_load_yaml(text, max_nodes=24)["b"][2] == [1, 2, 3, 4]
    with pytest.raises(YamlLimitError):
        safe_load_yaml(text, max_nodes=23)


def test_depth_limit_counts_depth_through_aliases():
    chain = "a0: &a0 [1]\n" + "".join(f"a{i}: &a{i} [[*a{i - 1}]]\n" for i in range(1, 40))  # depth 2 per alias
    with pytest.raises(YamlLimitError, match="nested deeper than 64"):
        safe_load_yaml(chain)
    assert safe_load_yaml(chain, max_depth=100)["a1"] == [[[1]]]
    with pytest.raises(YamlLimitError, match="nested deeper than 64"):
        safe_load_yaml("x:\n" + "".join("  " * (i + 1) + "-\n" for i in range(70)))
    with pytest.raises(yaml.YAMLError):  # libyaml's own flow limit: an error, never a RecursionError
        safe_load_yaml("[" * 5000 + "]" * 5000)


def test_huge_text_is_refused():
    with pytest.raises(YamlLimitError, match="MiB"):
        safe_load_yaml("#" * (typed.MAX_YAML_CHARS + 1))


def test_load_yaml_file_names_the_file(tmp_path):
    class Bad(UserError):
        pass

    p = tmp_path / "x.yaml"
    p.write_text(yaml_bomb())
    with pytest.raises(Bad, match=r"x\.yaml: not valid YAML: line \d+: more than") as info:
        typed.load_yaml_file(p, Bad)
    assert "\n" not in str(info.value)
    p.write_bytes(b"a: \xff\n")
    with pytest.raises(Bad, match="UTF-8"):
        typed.load_yaml_file(p, Bad)
    p.write_text("a: 1\n" * 100)
    with pytest.raises(Bad, match="larger than"):
        typed.load_yaml_file(p, Bad, max_bytes=64)
    with pytest.raises(Bad, match="cannot read"):
        typed.load_yaml_file(tmp_path / "absent.yaml", Bad)


@dataclasses.dataclass(frozen=True)
class _Cfg:
    steps: int = 1
    name: str = "x"


def test_typed_messages_cap_the_echoed_value():
    huge = list(range(1_000_000))
    with pytest.raises(typed.TypedConfigError) as info:
        typed.from_mapping(_Cfg, {"steps": huge}, source="cfg.yaml")
    assert "cfg.yaml" in str(info.value) and "steps" in str(info.value) and len(str(info.value)) < 200
    with pytest.raises(typed.TypedConfigError) as info:
        typed.from_mapping(_Cfg, {"k" * 100_000: 1}, source="cfg.yaml")
    assert len(str(info.value)) < 300
    with pytest.raises(typed.TypedConfigError) as info:
        typed.apply_overrides({"steps": 1}, {}, ["steps" * 10_000 + "=1"])
    assert len(str(info.value)) < 400


def test_show_is_bounded():
    nested: list = [1]
    for _ in range(100):
        nested = [nested, nested]  # 2**100 leaves if expanded
    assert len(show(nested)) <= MAX_SHOWN_CHARS
    assert len(show("x" * 10**6)) <= MAX_SHOWN_CHARS
    assert show(1.5) == "1.5" and show("ab") == "'ab'" and show(None) == "None"
    assert show("abcdef", limit=5) == "'a..."


@dataclasses.dataclass(frozen=True, kw_only=True)
class _Section:
    """A section of a format others extend: one required key, two optional keys, the rest kept."""

    depth_m: float
    label: str | None = typed.optional_key()
    size: tuple[int | float, int | float] | None = typed.optional_key()
    others: dict = typed.other_keys()


@dataclasses.dataclass(frozen=True, kw_only=True)
class _File:
    section: _Section
    items: tuple[_Section, ...] = ()
    others: dict = typed.other_keys()


@pytest.mark.parametrize(
    "data",
    [
        {"section": {"depth_m": 1.5}},
        {"section": {"depth_m": 2.0, "label": "a", "size": [768, 800.0], "vendor_key": {"x": [1, 2]}}},
        {"section": {"zz": 1, "depth_m": 1.0, "aa": None}, "items": [{"depth_m": 3.0, "label": "b"}], "top": "kept"},
        {"section": {"depth_m": 1.0, "others": 5}, "others": {"a": 1}},  # a key named like the field is just a key
    ],
)
def test_optional_and_other_keys_make_to_plain_the_inverse(data):
    """Absent keys stay absent, unknown keys are kept (in their order) instead of refused, and a number keeps
    its type where the annotation allows both (768 an int, 800.0 a float)."""
    built = typed.from_mapping(_File, data, source="f.yaml")
    plain = typed.to_plain(built)
    assert plain == {**data, "items": data.get("items", [])}
    assert list(plain["section"]) == ["depth_m", *[k for k in ("label", "size") if k in data["section"]]] + [
        k for k in data["section"] if k not in ("depth_m", "label", "size")
    ]
    if "size" in data["section"]:
        assert [type(v) for v in built.section.size] == [int, float]
    assert typed.from_mapping(_File, plain, source="again") == built


def test_other_keys_are_not_checked_but_named_keys_are():
    with pytest.raises(typed.TypedConfigError, match=r"f.yaml: config key 'section.size\[1\]': expected a number"):
        typed.from_mapping(_File, {"section": {"depth_m": 1.0, "size": [1, "x"]}}, source="f.yaml")
    with pytest.raises(typed.TypedConfigError, match=r"config key 'section.size': expected a list of 2 numbers"):
        typed.from_mapping(_File, {"section": {"depth_m": 1.0, "size": [1]}}, source="f.yaml")
    with pytest.raises(typed.TypedConfigError, match=r"missing config key\(s\) \['items\[0\].depth_m'\]"):
        typed.from_mapping(_File, {"section": {"depth_m": 1.0}, "items": [{}]}, source="f.yaml")
    with pytest.raises(typed.TypedConfigError, match=r"'items': expected a list of mappings"):
        typed.from_mapping(_File, {"section": {"depth_m": 1.0}, "items": 3}, source="f.yaml")
    with pytest.raises(typed.TypedConfigError, match="decimal point"):
        typed.from_mapping(_File, {"section": {"depth_m": "1e-5"}}, source="f.yaml")
    with pytest.raises(typed.TypedConfigError, match="expected a number"):
        typed.from_mapping(_File, {"section": {"depth_m": 1.0, "size": [True, 1]}}, source="f.yaml")


def test_an_other_key_that_is_also_a_field_is_a_bug():
    with pytest.raises(ValueError, match="also a field"):
        typed.to_plain(_Section(depth_m=1.0, others={"label": "x"}))
