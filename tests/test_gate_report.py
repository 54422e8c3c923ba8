"""``scripts/gate_report.py``'s keep-fraction curve read from a run's episode log."""

from __future__ import annotations

import json

from conftest import load_script


def test_keep_fraction_curve_bins_training_episodes_and_skips_other_lines(tmp_path):
    lines = [
        {"length": 10, "red/keep_fraction": k, "blue/keep_fraction": k + 0.2}
        for k in (0.0, 0.2, 0.4)
    ]
    lines.insert(1, {"eval/episode": 1, "eval/chaser/win_rate": 1.0})  # an evaluation line
    path = tmp_path / "episodes.jsonl"
    path.write_text("\n".join(json.dumps(x) for x in lines) + "\n")
    curve = load_script("gate_report").keep_fraction_curve(path, bin_size=2)
    assert [(r["first"], r["last"]) for r in curve] == [(1, 2), (3, 3)]
    assert abs(curve[0]["keep"] - 0.2) < 1e-9 and abs(curve[1]["keep"] - 0.5) < 1e-9
