import subprocess
import sys


def test_import_rigsim_leaves_mitsuba_and_torch_out():
    code = "import sys, rigsim; print('mitsuba' in sys.modules, 'drjit' in sys.modules, 'torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["False", "False", "False"]
