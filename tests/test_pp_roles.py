"""scripts/pp_roles.py: the predator-prey round-robin by role, from face-off JSONs."""

from __future__ import annotations

import json

import pytest
from conftest import load_script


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
    table = roles.role_table([f])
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
    v = roles.role_table(fs)["variants"]["a"]["predator"]["length"]
    assert v["mean"] == pytest.approx(12.0) and v["seeds"] == 2
    # t(1) = 12.706, sd = 2.83, se = 2.0
    assert v["high"] - v["mean"] == pytest.approx(12.706 * 2.0, rel=1e-3)
    # a fraction's interval is clipped to [0, 1]: prey left 0.0 and 0.1 give 0.05 +- 0.64
    fs[1]["records"][0]["side2_survivors"] = 2
    frac = roles.role_table(fs)["variants"]["a"]["predator"]["prey_fraction"]
    assert frac["mean"] == pytest.approx(0.05)
    assert frac["low"] == 0.0 and frac["high"] == pytest.approx(0.05 + 12.706 * 0.05, rel=1e-3)
    one = roles.role_table(fs[:1])["variants"]["a"]["predator"]["length"]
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
    table = roles.role_table(fs)
    m = table["matrix"]
    assert m["a"]["b"] == {"rounds": 2, "length": 15.0, "prey_fraction": pytest.approx(0.025)}
    assert m["a"]["c"] == {"rounds": 1, "length": 500.0, "prey_fraction": 1.0}
    assert m["b"]["a"]["length"] == 40.0 and m["c"]["a"]["length"] == 30.0
    assert "b" not in m["c"]  # b and c never met
    md = roles.to_markdown(table)
    assert "| a | — | 15.0 / 0.025 | 500.0 / 1.000 |" in md
