"""gamfq_trl.evaluation.roles and scripts/pp_roles.py: predator-prey face-offs by role."""

from __future__ import annotations

import json

import pytest
from conftest import load_script

from gamfq_trl.evaluation.roles import (
    fixed_role_rows,
    fixed_roles_markdown,
    role_records,
    role_table,
    roles_markdown,
)


@pytest.fixture(scope="module")
def roles():
    return load_script("pp_roles")


def faceoff(side1: str, side2: str, rounds: list[tuple[str, int, int]]) -> dict:
    """A face-off JSON with ``rounds`` of (side1's group, length, prey alive at the end)."""
    records = []
    for group, length, prey_alive in rounds:
        pred_first = group == "predator"
        records.append(
            {
                "side1_group": group,
                "length": length,
                "side1_survivors": 40 if pred_first else prey_alive,
                "side2_survivors": prey_alive if pred_first else 40,
            }
        )
    return {
        "side1": side1,
        "side2": side2,
        "task": "predator_prey",
        "env_options": {"n_prey": 20},
        "records": records,
    }


def test_role_table_pools_each_run_in_each_role(roles):
    # fast/s0 catches in 10 steps and its prey hold out 30; slow/s0 the other way round
    f = faceoff("fast/s0", "slow/s0", [("predator", 10, 0), ("prey", 30, 2)])
    table = role_table([f])
    assert table["runs"]["fast/s0"]["predator"] == {
        "rounds": 1,
        "length": 10.0,
        "prey_fraction": 0.0,
    }
    assert table["runs"]["fast/s0"]["prey"]["length"] == 30.0
    assert table["runs"]["fast/s0"]["prey"]["prey_fraction"] == pytest.approx(0.1)
    assert table["runs"]["slow/s0"]["predator"]["length"] == 30.0
    assert table["runs"]["slow/s0"]["prey"]["length"] == 10.0


def test_variant_interval_is_over_seeds(roles):
    fs = [
        faceoff("a/s0", "b/s0", [("predator", 10, 0), ("prey", 20, 0)]),
        faceoff("a/s1", "b/s1", [("predator", 14, 0), ("prey", 20, 0)]),
    ]
    v = role_table(fs)["variants"]["a"]["predator"]["length"]
    assert v["mean"] == pytest.approx(12.0) and v["seeds"] == 2
    # t(1) = 12.706, sd = 2.83, se = 2.0
    assert v["high"] - v["mean"] == pytest.approx(12.706 * 2.0, rel=1e-3)
    # a fraction's interval is clipped to [0, 1]: prey left 0.0 and 0.1 give 0.05 +- 0.64
    fs[1]["records"][0]["side2_survivors"] = 2
    frac = role_table(fs)["variants"]["a"]["predator"]["prey_fraction"]
    assert frac["mean"] == pytest.approx(0.05)
    assert frac["low"] == 0.0 and frac["high"] == pytest.approx(0.05 + 12.706 * 0.05, rel=1e-3)
    one = role_table(fs[:1])["variants"]["a"]["predator"]["length"]
    assert one["low"] is None and one["seeds"] == 1


def test_main_writes_tables_and_rejects_other_tasks(roles, tmp_path, capsys):
    (tmp_path / "faceoffs").mkdir()
    f = faceoff("a/s0", "b/s0", [("predator", 10, 0), ("prey", 20, 3)])
    (tmp_path / "faceoffs" / "faceoff_a_s0__b_s0.json").write_text(json.dumps(f))
    assert roles.main([str(tmp_path)]) == 0
    assert "| a | 1 | 10.0 | 0.000 | 20.0 | 0.150 |" in (tmp_path / "pp_roles.md").read_text()
    assert json.loads((tmp_path / "pp_roles.json").read_text())["runs"]["b/s0"]
    f["task"] = "battle"
    (tmp_path / "faceoffs" / "faceoff_a_s0__b_s0.json").write_text(json.dumps(f))
    assert roles.main([str(tmp_path)]) == 2
    assert "not predator_prey" in capsys.readouterr().err
    assert roles.main([str(tmp_path / "nowhere")]) == 2
    assert "no faceoffs/faceoff_*.json under" in capsys.readouterr().err


def test_matrix_keeps_each_opponent_apart(roles):
    # a's predators catch b's prey in 10 steps and never c's (500 steps, all 20 prey left);
    # pooled, a's predator length would be 255, the matrix keeps both cells
    fs = [
        faceoff("a/s0", "b/s0", [("predator", 10, 0), ("prey", 40, 0)]),
        faceoff("a/s0", "c/s0", [("predator", 500, 20), ("prey", 30, 0)]),
        faceoff("a/s1", "b/s0", [("predator", 20, 1)]),
    ]
    table = role_table(fs)
    m = table["matrix"]
    assert m["a"]["b"] == {"rounds": 2, "length": 15.0, "prey_fraction": pytest.approx(0.025)}
    assert m["a"]["c"] == {"rounds": 1, "length": 500.0, "prey_fraction": 1.0}
    assert m["b"]["a"]["length"] == 40.0 and m["c"]["a"]["length"] == 30.0
    assert "b" not in m["c"]  # b and c never met
    md = roles_markdown(table)
    assert "| a | — | 15.0 / 0.025 | 500.0 / 1.000 |" in md


def test_fixed_role_rows_score_only_the_run_side():
    # a/s0 vs scripted: as predators 10 and 20 steps, as prey 30 steps with 2 prey left;
    # a/s1: predators 30 steps. scripted's own rounds must not enter a's rows.
    fs = [
        faceoff("a/s0", "scripted", [("predator", 10, 0), ("predator", 20, 0), ("prey", 30, 2)]),
        faceoff("a/s1", "scripted", [("predator", 30, 1)]),
    ]
    rows = {(r["variant"], r["role"]): r for r in fixed_role_rows({"scripted": fs})}
    assert set(rows) == {("a", "predator"), ("a", "prey")}
    pred = rows["a", "predator"]
    assert pred["opponent"] == "scripted" and pred["seeds"] == 2 and pred["rounds"] == 3
    assert pred["length"]["mean"] == pytest.approx(20.0)  # pooled over 3 rounds
    assert pred["per_seed"] == [15.0, 30.0]
    assert pred["length_seeds"]["mean"] == pytest.approx(22.5)  # mean of seed means
    # sd over rounds 10, se 5.77: 95% normal half-width 11.3
    assert pred["length"]["high"] - 20.0 == pytest.approx(1.96 * 10 / 3**0.5, rel=1e-6)
    assert pred["prey_fraction"]["mean"] == pytest.approx(1 / 60)
    prey = rows["a", "prey"]
    assert prey["seeds"] == 1 and prey["length"] == {"mean": 30.0, "low": 30.0, "high": 30.0}
    assert prey["length_seeds"]["low"] is None  # one seed, no interval over seeds
    # the episode limit bounds the intervals: two prey rounds of 500 and 480 steps
    lim = faceoff("b/s0", "scripted", [("prey", 500, 3), ("prey", 480, 3)])
    lim["env_options"]["max_steps"] = 500
    (capped,) = fixed_role_rows({"scripted": [lim]})
    assert capped["length"]["mean"] == 490.0 and capped["length"]["high"] == 500.0
    md = fixed_roles_markdown(list(rows.values()))
    assert "| a | scripted | predator | 2 | 3 | 20.0 (8.7-31.3) |" in md


def test_role_records_take_a_faceoff_result():
    from gamfq_trl.evaluation.faceoff import FaceoffResult

    f = faceoff("a/s0", "b/s0", [("prey", 12, 5)])
    res = FaceoffResult(
        side1="a/s0", side2="b/s0", algo1="x", algo2="y", path1=None, path2=None,
        task="predator_prey", rule="fraction", rounds=1, seed=0, num_envs=1, which="final",
        env_options=f["env_options"], records=f["records"],
    )  # fmt: skip
    assert role_records(res) == role_records(f)
    assert role_records(res)[0] == ("b/s0", "predator", {"length": 12.0, "prey_fraction": 0.25})
    with pytest.raises(TypeError, match="expected a face-off dict or FaceoffResult"):
        role_records(["not", "a", "faceoff"])
