"""``scripts/pp_compare.py``: which rounds each predator-prey figure reads, and bad input."""

from __future__ import annotations

import json

import pytest
from conftest import load_script
from test_faceoff import _train

pp = load_script("pp_compare")

# two rounds of a side-swapped face-off: in the first side 1 plays the predators, in the
# second side 1 plays the prey
RECORDS = [
    {"side1_group": "predator", "side1_survivors": 40, "side2_survivors": 5, "length": 300},
    {"side1_group": "prey", "side1_survivors": 10, "side2_survivors": 40, "length": 120},
]


def test_prey_fractions_read_only_the_rounds_where_that_side_was_the_prey():
    assert pp.prey_fractions(RECORDS, "side2", 20) == [0.25]
    assert pp.prey_fractions(RECORDS, "side1", 20) == [0.5]


def test_predator_lengths_read_only_the_rounds_where_that_side_hunted():
    assert pp.predator_lengths(RECORDS, "side1") == [300.0]
    assert pp.predator_lengths(RECORDS, "side2") == [120.0]


def test_mean_ci_contains_the_mean_and_is_zero_width_for_constant_values():
    ci = pp.mean_ci([1.0, 2.0, 3.0])
    assert ci["low"] < ci["mean"] == 2.0 < ci["high"] and ci["n"] == 3
    flat = pp.mean_ci([0.0, 0.0])
    assert flat["low"] == flat["high"] == 0.0


def test_a_missing_run_is_a_one_line_error(tmp_path, capsys):
    assert pp.main([str(tmp_path / "nope")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and "\n" not in err


def test_bad_rounds_or_horizon_is_a_one_line_usage_error(tmp_path, capsys):
    for bad in (["--horizon", "0"], ["--rounds", "1"]):
        with pytest.raises(SystemExit) as exit_info:
            pp.main([str(tmp_path), *bad])
        assert exit_info.value.code == 2
        assert "--horizon" in capsys.readouterr().err


def test_horizon_ends_every_round_within_it_for_both_predator_teams(tmp_path, capsys):
    run = _train(tmp_path / "pp", "mfq", task="predator_prey", n_predator=4, n_prey=4)
    assert pp.main([str(run), "--rounds", "4", "--horizon", "3"]) == 0
    out = json.loads((run / "pp_compare_scripted_h3.json").read_text())
    assert out["horizon"] == 3
    for key in ("steps_our_predators", "steps_fixed_predators", "steps_our_prey_hold_out"):
        assert 1 <= out[key]["mean"] <= 3, (key, out[key])
    # the fixed predators' figures pool both halves of the fixed-vs-fixed face-off
    assert out["caught_by_fixed_predators"]["n"] == 4
    assert "steps_our_predators" in capsys.readouterr().out


def test_a_snapshots_figures_go_to_their_own_file(tmp_path):
    run = _train(tmp_path / "pp", "mfq", task="predator_prey", n_predator=4, n_prey=4)
    assert pp.main([str(run), "--rounds", "2", "--horizon", "2", "--which", "last"]) == 0
    out = json.loads((run / "pp_compare_scripted_last_h2.json").read_text())
    assert out["which"] == "last" and out["horizon"] == 2
    assert not (run / "pp_compare_scripted_h2.json").exists()


def test_a_run_can_be_the_opponent_itself_the_fixed_figures_are_then_its_own(tmp_path):
    run = _train(tmp_path / "pp", "mfq", task="predator_prey", n_predator=4, n_prey=4)
    assert pp.main([str(run), "--rounds", "4", "--horizon", "3", "--opponent", str(run)]) == 0
    label = pp.opponent_label(str(run))
    assert label == f"run-{run.parent.name}-pp"
    out = json.loads((run / f"pp_compare_{label}_h3.json").read_text())
    # run against itself twice with one seed: the "fixed" face-off replays the same rounds,
    # so its prey figure pools exactly the two halves seen from our side
    kept, caught, fixed = (
        out[k] for k in ("kept_by_our_prey", "caught_by_our_predators", "kept_by_fixed_prey")
    )
    pooled = (kept["mean"] * kept["n"] + (1 - caught["mean"]) * caught["n"]) / fixed["n"]
    assert fixed["n"] == kept["n"] + caught["n"] == 4
    assert fixed["mean"] == pytest.approx(pooled)
    assert pp.opponent_label("scripted") == "scripted"


def test_an_opponent_run_of_another_task_is_a_one_line_error(tmp_path, capsys):
    pp_run = _train(tmp_path / "pp", "mfq", task="predator_prey", n_predator=4, n_prey=4)
    battle = _train(tmp_path / "battle", "mfq")
    capsys.readouterr()  # the trainings' progress bars
    assert pp.main([str(pp_run), "--rounds", "2", "--opponent", str(battle)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and "\n" not in err


def test_another_eval_seed_goes_to_its_own_file_and_is_recorded(tmp_path):
    run = _train(tmp_path / "pp", "mfq", task="predator_prey", n_predator=4, n_prey=4)
    assert pp.main([str(run), "--rounds", "2", "--horizon", "2", "--seed", "3"]) == 0
    out = json.loads((run / "pp_compare_scripted_h2_seed3.json").read_text())
    assert (out["seed"], out["rounds"]) == (3, 2)
    assert not (run / "pp_compare_scripted_h2.json").exists()
