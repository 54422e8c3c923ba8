"""Team spread (``gamfq_trl.evaluation.formation``) and ``scripts/team_spread.py``."""

from __future__ import annotations

import json
import math

import pytest
import torch
from conftest import load_script

from gamfq_trl.evaluation import load_run
from gamfq_trl.evaluation.formation import spread_trace, team_spread

script = load_script("team_spread")


def test_team_spread_is_the_mean_distance_of_living_agents_to_their_centroid():
    pos = torch.tensor([[[0, 0], [2, 0], [40, 40]], [[1, 1], [5, 5], [9, 9]]])
    mask = torch.tensor([[True, True, False], [True, False, False]])
    spread = team_spread(pos, mask)
    assert spread[0].item() == pytest.approx(1.0)  # the dead agent at (40, 40) is ignored
    assert math.isnan(spread[1].item())  # one living agent: no spread


def test_spread_trace_of_mirrored_fixed_teams_starts_level():
    scripted = load_run("scripted")
    trace = spread_trace(scripted, scripted, task="battle", steps=[0, 3], worlds=2)
    assert trace["steps"] == [0, 3] and trace["task"] == "battle"
    # both teams start in the same 5x5 block shape, 25 agents each
    assert trace["red"]["alive"][0] == trace["blue"]["alive"][0] == 25.0
    assert trace["red"]["spread"][0] == pytest.approx(trace["blue"]["spread"][0])
    assert trace["red"]["spread"][0] > 1.0


def test_script_writes_the_trace_and_rejects_bad_steps(tmp_path, capsys):
    out = tmp_path / "spread.json"
    args = ["scripted", "chaser", "--task", "battle", "--steps", "0,2", "--worlds", "1"]
    assert script.main([*args, "--out", str(out)]) == 0
    trace = json.loads(out.read_text())
    assert trace["labels"] == {"red": "scripted", "blue": "chaser"}
    assert len(trace["blue"]["spread"]) == 2
    capsys.readouterr()
    assert script.main(["scripted", "chaser", "--task", "battle", "--steps", "-1"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and "steps" in err and "\n" not in err
    assert script.main([str(tmp_path / "nope"), "scripted"]) == 2
