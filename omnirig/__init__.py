"""omnirig: the end-to-end workflows that use all four packages together.

`scenes` -> `rigsim` -> `benchmark` -> `omnids` is the direction of imports between the four packages;
this package sits on top of them. It holds what renders, predicts, scores and reports in one go:
the demo (`make demo`, `omnids demo`), rig design studies (`rigsim study`) and the robustness
benchmark (`omnibench robustness`). The CLIs of the lower packages import it lazily, inside the
subcommand that needs it, so that `import rigsim` / `import benchmark` stay light.
"""
