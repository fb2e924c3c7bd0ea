"""bench/resume/cpu-v2: the committed state of the version-2 training run must stay resumable by the
committed recipe (bash bench/results_train.sh v2 copies it into the run folder and passes --resume)."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
STATE = REPO / "bench" / "resume" / "cpu-v2"


def test_committed_state_matches_the_recipe_and_its_log():
    if not (STATE / "last.pt").is_file():
        pytest.skip("no committed run state (the cpu-v2 run has finished or was never started)")
    from omnicore import typed
    from omnicore.typed import safe_load_yaml
    from omnids.config import config_from_dict
    from omnids.engine import read_training_state, resume_changes
    from omnids.run import load_run_config

    state = read_training_state(STATE / "last.pt")  # weights_only, format and fields checked
    recipe = load_run_config("cpu-v2")
    # the engine's own rule: what `omnids train --resume` would refuse
    assert resume_changes(state["train_config"], recipe.train) == [], "cpu-v2.yaml changed since the committed state"
    run_doc = safe_load_yaml((STATE / "config.yaml").read_text())  # the model config and, under train:, the run's
    stored = config_from_dict({k: v for k, v in run_doc.items() if k != "train"}, "config.yaml")
    assert typed.to_plain(stored) == typed.to_plain(recipe.model), "the recipe's model changed since the state"
    rows = list(csv.DictReader((STATE / "train_log.csv").open()))
    assert int(rows[-1]["step"]) == state["step"]
