"""omnicore.files: the confinement rule and canonical JSON."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from omnicore.errors import UnsafePathError
from omnicore.files import canonical_json, confined_path, resolves_inside, sha256_json


def test_resolves_inside_follows_dots_and_symlinks(tmp_path):
    root = tmp_path / "data"
    (root / "sub").mkdir(parents=True)
    (tmp_path / "elsewhere").mkdir()
    os.symlink(tmp_path / "elsewhere", root / "link_out")
    os.symlink(root / "sub", root / "link_in")
    assert resolves_inside(root, root) and resolves_inside(root, root / "sub" / "new.png")
    assert resolves_inside(root, root / "link_in" / "x") and resolves_inside(root, root / "sub" / ".." / "y")
    assert not resolves_inside(root, root / ".." / "data2")  # a sibling whose name starts like the root
    assert not resolves_inside(root, root / "link_out" / "x") and not resolves_inside(root, "/etc/passwd")
    assert confined_path(root, "sub/a.png") == root / "sub" / "a.png"
    with pytest.raises(UnsafePathError, match=r"c.yaml: img_fmt: 'link_out/a.png' resolves to .*outside"):
        confined_path(root, "link_out/a.png", "c.yaml", "img_fmt")


def test_canonical_json_is_the_same_text_for_the_same_value():
    value = {"b": {3, 1, 2}, "a": (1, np.float32(0.5)), "c": np.arange(3)}
    assert canonical_json(value) == '{"a": [1, 0.5], "b": [1, 2, 3], "c": [0, 1, 2]}'
    assert canonical_json(value, compact=True) == '{"a":[1,0.5],"b":[1,2,3],"c":[0,1,2]}'
    # a set of strings hashes the same under any hash seed (list(set) would not)
    code = "from omnicore.files import sha256_json; print(sha256_json({'t': {'x', 'y', 'zz', 'w'}}))"
    seen = {
        subprocess.run(
            [sys.executable, "-c", code], env={**os.environ, "PYTHONHASHSEED": seed}, capture_output=True, text=True
        ).stdout
        for seed in ("1", "2", "3")
    }
    assert seen == {sha256_json({"t": ["w", "x", "y", "zz"]}) + "\n"}
