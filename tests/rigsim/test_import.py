import subprocess
import sys


def test_import_rigsim_leaves_mitsuba_and_torch_out():
    code = "import sys, rigsim; print('mitsuba' in sys.modules, 'drjit' in sys.modules, 'torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["False", "False", "False"]


def test_the_dataset_contract_modules_are_core():
    """rigsim.extras (extras reader/writer), rigsim.riginfo and rigsim.section need neither Mitsuba nor the
    scenes package (the benchmark and the network read datasets through them)."""
    code = (
        "import sys, rigsim.extras, rigsim.riginfo, rigsim.section; "
        "print(*(m in sys.modules for m in ('mitsuba', 'drjit', 'torch', 'scenes')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["False"] * 4
