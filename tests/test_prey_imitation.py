"""The prey imitation diagnostic (``scripts/prey_imitation.py``) and ``move_distances``."""

from __future__ import annotations

import json

import pytest
import torch
from conftest import load_script
from test_faceoff import _train
from test_flee import TABLE, _td

from gamfq_trl.evaluation.flee import move_distances

prey_imitation = load_script("prey_imitation")


def test_move_distances_bar_the_wall_and_mark_only_living_prey():
    td = _td([[9, 10], [1, 10]], [0, 0], prey_mask=[True, False])
    dist, counted = move_distances(td, TABLE, predator_width=2, map_size=28)
    assert dist.shape == (1, 2, len(TABLE.moves))
    assert counted.tolist() == [[True, False]]
    far = TABLE.moves.index((-2, -1))
    assert dist[0, 0].argmax() == far and dist[0, 0, far] == pytest.approx(26**0.5)
    # prey 1 stands at x = 1: every move to x < 1 leaves the interior and is barred
    left = [i for i, (dx, _) in enumerate(TABLE.moves) if dx < 0]
    assert (dist[0, 1, left] == -1).all() and (dist[0, 1, TABLE.stay] > 0).all()


def test_margin_loss_is_zero_only_once_a_farthest_move_leads_by_the_margin():
    farthest = torch.tensor([[True, False, False]])
    counted = torch.tensor([True])
    loss = prey_imitation.margin_loss
    assert loss(torch.tensor([[1.0, 0.0, 0.5]]), farthest, counted, 0.1) == 0.0
    assert loss(torch.tensor([[1.0, 0.95, 0.0]]), farthest, counted, 0.1) == pytest.approx(0.05)
    assert loss(torch.tensor([[0.0, 1.0, 0.0]]), farthest, counted, 0.1) == pytest.approx(1.1)
    # an agent that does not count adds nothing; none counted: zero with a gradient
    q = torch.tensor([[0.0, 1.0, 0.0]], requires_grad=True)
    out = loss(q, farthest, torch.tensor([False]), 0.1)
    out.backward()
    assert out == 0.0 and q.grad is not None


def test_fitting_makes_the_greedy_prey_flee_more_and_leaves_the_run_untouched(tmp_path, capsys):
    run = _train(tmp_path / "pp", "mfq", task="predator_prey", n_predator=4, n_prey=4)
    before = {p.name: p.stat().st_mtime_ns for p in (run / "checkpoints").iterdir()}
    argv = [str(run), "--fresh", "--iterations", "3", "--rounds", "4", "--horizon", "4"]
    argv += ["--updates", "60", "--lr", "3e-3", "--score-rounds", "2"]
    assert prey_imitation.main(argv) == 0
    out = json.loads((run / "prey_imitation_scripted_fresh.json").read_text())
    log = out["iterations_log"]
    assert len(log) == 4 and all(row["prey_steps"] > 0 for row in log)
    assert log[-1]["best"] > log[0]["best"]  # a fresh network fits the rule it is taught
    assert log[0]["loss"] > log[-2]["loss"]
    assert 0.0 <= out["kept_after"]["mean"] <= 1.0 and "kept_before" in out
    assert {p.name: p.stat().st_mtime_ns for p in (run / "checkpoints").iterdir()} == before
    assert "kept after" in capsys.readouterr().out


def test_a_random_opponent_is_a_one_line_error(tmp_path, capsys):
    run = _train(tmp_path / "pp", "mfq", task="predator_prey", n_predator=4, n_prey=4)
    capsys.readouterr()
    assert prey_imitation.main([str(run), "--opponent", "random"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and "--opponent" in err and "\n" not in err


def test_an_odd_number_of_face_off_rounds_is_a_usage_error(capsys):
    with pytest.raises(SystemExit):
        prey_imitation.parse_args(["run", "--score-rounds", "3"])
    assert "--score-rounds 3" in capsys.readouterr().err


def test_fit_against_self_plays_the_runs_own_predators_and_writes_its_own_file(tmp_path):
    run = _train(tmp_path / "pp", "mfq", task="predator_prey", n_predator=4, n_prey=4)
    argv = [str(run), "--fit-against", "self", "--iterations", "1", "--rounds", "2"]
    assert (
        prey_imitation.main([*argv, "--horizon", "3", "--updates", "2", "--score-rounds", "0"]) == 0
    )
    out = json.loads((run / "prey_imitation_scripted_fit_self.json").read_text())
    assert out["fit_against"] == "self" and "kept_after" not in out
    assert prey_imitation.main([str(run), "--fit-against", "random"]) == 2
