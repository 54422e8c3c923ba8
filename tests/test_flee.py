"""The prey-move diagnostic (``gamfq_trl.evaluation.flee``, ``scripts/prey_moves.py``)."""

from __future__ import annotations

import json

import pytest
import torch
from conftest import load_script
from tensordict import TensorDict
from test_faceoff import _train

from gamfq_trl.evaluation.actions import action_table
from gamfq_trl.evaluation.flee import (
    FleeCounts,
    flee_counts,
    flee_rates,
    move_distances,
    move_value_gaps,
)

TABLE = action_table("prey")
prey_moves = load_script("prey_moves")


def _td(prey_pos, actions, prey_mask=None) -> TensorDict:
    n = len(prey_pos)
    return TensorDict(
        {
            "prey": {
                "position": torch.tensor([prey_pos]),
                "mask": torch.tensor([prey_mask or [True] * n]),
                "action": torch.tensor([actions]),
            },
            # one 2x2 predator covering (12..13, 10..11)
            "predator": {"position": torch.tensor([[[12, 10]]]), "mask": torch.tensor([[True]])},
        },
        [1],
    )


def test_moves_away_toward_and_into_the_wall_are_told_apart():
    away, toward = TABLE.moves.index((-2, -1)), TABLE.moves.index((1, 0))
    # from (9, 10), 3 cells left of the predator: (-2, -1) is the farthest move (sqrt 26);
    # prey 0 takes it, prey 1 steps toward, prey 2 at the wall tries to leave the map
    # (counts as staying, not the farthest), prey 3 is dead (not counted)
    td = _td(
        [[9, 10], [9, 10], [1, 10], [9, 10]],
        [away, toward, TABLE.moves.index((-2, 0)), toward],
        prey_mask=[True, True, True, False],
    )
    counts = flee_counts(td, TABLE, predator_width=2, map_size=28)
    assert (counts.steps, counts.closer, counts.best) == (3, 1, 1)
    # gaps: prey 1 sqrt(26) - 2, prey 2 from 11 to the farthest allowed (1, 8): sqrt(125) - 11
    want = (26**0.5 - 2) + (125**0.5 - 11)
    assert counts.gap == pytest.approx(want, rel=1e-5)
    assert flee_rates(counts)["closer"] == pytest.approx(1 / 3)


def test_counts_add_and_empty_rates_are_empty():
    total = FleeCounts(2, 1, 1, 0.5) + FleeCounts(1, 0, 1, 1.0)
    assert total == FleeCounts(3, 1, 2, 1.5)
    assert flee_rates(FleeCounts(0, 0, 0, 0.0)) == {}


def test_the_script_scores_the_run_and_both_references(tmp_path, capsys):
    run = _train(tmp_path / "pp", "mfq", task="predator_prey", n_predator=4, n_prey=4)
    assert prey_moves.main([str(run), "--rounds", "2", "--horizon", "3"]) == 0
    out = json.loads((run / "prey_moves_scripted.json").read_text())
    assert out["scripted"]["closer"] == 0.0 and out["scripted"]["best"] == 1.0
    assert out["ours"]["prey_steps"] > 0 and 0.0 <= out["random"]["closer"] <= 1.0
    assert out["ours"]["q_spread"] >= out["ours"]["q_lead"] >= 0.0  # a Q network's prey
    assert "q_lead" not in out["scripted"]
    assert "random" in capsys.readouterr().out


def test_a_battle_run_is_a_one_line_error(tmp_path, capsys):
    run = _train(tmp_path / "b", "mfq", n_red=4, n_blue=4)
    capsys.readouterr()  # the training's progress bar
    assert prey_moves.main([str(run)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and "\n" not in err


def test_value_gaps_measure_how_far_the_farthest_move_trails_the_greedy_one():
    td = _td([[9, 10], [9, 10]], [0, 0], prey_mask=[True, False])
    dist, counted = move_distances(td, TABLE, predator_width=2, map_size=28)
    far = TABLE.moves.index((-2, -1))
    q = torch.zeros(1, 2, len(TABLE.moves))
    q[0, 0, TABLE.stay], q[0, 0, far] = 1.0, 0.7  # the greedy move stays, 0.3 above
    q[0, 0, TABLE.moves.index((1, 0))] = -0.5
    gaps = move_value_gaps(q, dist, counted)
    assert gaps["steps"] == 1  # the dead prey does not count
    assert gaps["lead"] == pytest.approx(0.3) and gaps["spread"] == pytest.approx(1.5)
    assert gaps["scale"] == pytest.approx(1.0)
    q[0, 0, far] = 2.0
    assert move_value_gaps(q, dist, counted)["lead"] == 0.0
