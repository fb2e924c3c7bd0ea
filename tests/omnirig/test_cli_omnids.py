"""The omnids CLI before the heavy imports: a mistyped path or rig is refused without importing torch."""

import subprocess
import sys


def _run(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)


def test_a_mistyped_dataset_or_rig_is_refused_before_torch_is_imported(tmp_path):
    cases = (
        ["predict", "--data", str(tmp_path / "no_such_dataset"), "--out", str(tmp_path / "p")],
        ["eval", "--method", "sweep", "--data", str(tmp_path / "no_such_dataset"), "--out", str(tmp_path / "e")],
        ["latency", "--rig", "no-such-rig"],
    )
    # one fresh interpreter for the three commands (each start costs a second or two): torch is looked for after
    # each, and a marker line on both streams keeps each command's output apart
    code = (
        "import sys\nfrom omnirig.cli.omnids import main\n"
        f"for argv in {cases!r}:\n"
        "    rc = main(argv)\n"
        "    print('TORCH' if 'torch' in sys.modules or 'timm' in sys.modules else 'LIGHT', rc)\n"
        "    print('@@END', flush=True)\n"
        "    print('@@END', file=sys.stderr, flush=True)\n"
    )
    r = _run(code)
    outs, errs = r.stdout.split("@@END")[:-1], r.stderr.split("@@END")[:-1]
    assert len(outs) == len(errs) == len(cases), (r.stdout, r.stderr)
    for argv, out, err in zip(cases, outs, errs):
        assert out.split()[-2:] == ["LIGHT", "2"], (argv, out, err)
        assert "Traceback" not in err and err.strip().count("\n") == 0 and err.strip(), (argv, err)
    assert not (tmp_path / "p").exists() and not (tmp_path / "e").exists()


def test_latency_prints_a_table():
    from omnirig.cli.omnids import _latency_table

    text = _latency_table(
        {"mean_ms": 12.345, "median_ms": 12.0, "min_ms": 11.5, "runs": 10, "burn_in": 3, "device": "cpu"}
    )
    lines = text.splitlines()
    assert lines[0] == "omnids latency | cpu | 10 timed runs after 3 untimed"
    assert lines[1].split() == ["mean", "ms", "median", "ms", "min", "ms"]
    assert lines[2].split()[-3:] == ["12.3", "12.0", "11.5"]
