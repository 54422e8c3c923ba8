"""``scripts/pp_compare.py``: which rounds each predator-prey figure reads, and bad input."""

from __future__ import annotations

from conftest import load_script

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
