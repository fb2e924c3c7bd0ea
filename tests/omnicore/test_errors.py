"""omnicore.errors: the one-line message helpers."""

from omnicore.errors import describe, show


def test_describe_joins_known_parts():
    assert describe("a.yaml", "cameras[0].poly", "expected a list") == "a.yaml: cameras[0].poly: expected a list"
    assert describe(None, "", "bad") == "bad"


def test_show_cuts_long_values_with_an_ellipsis():
    text = show({"key": "v" * 500})
    assert text.endswith("...") and len(text) <= 80
    assert show([1, 2, 3]) == "[1, 2, 3]"
