"""scripts/bench_train.py: the side-by-side measurement with several worlds per step."""

from __future__ import annotations

import pytest
import torch
from conftest import load_script


@pytest.fixture(scope="module")
def bench():
    torch.set_num_threads(1)
    return load_script("bench_train")


def test_measure_with_two_worlds_counts_agents_per_world(bench, monkeypatch):
    monkeypatch.setattr(bench, "time_acting", lambda p, steps: 2.0)  # 4 env steps in 2 s
    res = bench.measure(
        "battle",
        steps=4,
        updates=1,
        batch_size=8,
        repeats=1,
        env_overrides={"num_envs": 2, "map_size": 16, "n_red": 3, "n_blue": 3},
    )
    assert set(res) == {"gamfq", "mfq"}
    for m in res.values():
        # alive agents per world step of both teams: 6 at most, not 12 for the two worlds
        assert 0 < m["agents"] <= 6
        # every env step steps both worlds: 4 x 2 world steps in 2 s
        assert m["acting_steps_s"] == pytest.approx(4.0)
        assert m["update_s"] > 0


def test_bad_num_envs_is_one_line_error(bench, monkeypatch, capsys):
    monkeypatch.setattr("sys.argv", ["bench_train.py", "--num-envs", "0"])
    with pytest.raises(SystemExit) as err:
        bench.main()
    assert err.value.code == 2
    assert "--num-envs 0 must be >= 1" in capsys.readouterr().err


def test_algos_side_by_side_with_options(bench, monkeypatch, capsys):
    assert bench.algo_overrides("pomfq:resample_mean_action=true,dirichlet_samples=5") == [
        "algo=pomfq",
        "algo.resample_mean_action=true",
        "algo.dirichlet_samples=5",
    ]
    old = "pomfq:resample_mean_action=true"
    monkeypatch.setattr(bench, "time_acting", lambda p, steps: 1.0)
    tiny = {"map_size": 16, "n_red": 3, "n_blue": 3}
    res = bench.measure("battle", 4, 1, 8, 1, tiny, algos=("pomfq", old))
    assert set(res) == {"pomfq", old} and all(m["update_s"] > 0 for m in res.values())
    monkeypatch.setattr(bench, "measure", lambda *a, **k: res)
    monkeypatch.setattr("sys.argv", ["bench_train.py", "--algos", f"pomfq,{old}"])
    bench.main()
    out = capsys.readouterr().out.splitlines()
    assert out[1].split() == ["pomfq", old]
    assert out[-1].startswith("update ms (all groups)") and len(out[-1].split()) == 6


def test_bench_builds_the_env_training_builds(bench):
    # the benchmark once built make_env's defaults: no minimap channels, so it timed a
    # 5-channel view encoder where training runs 7 channels
    p = bench.build("mfq", "battle")
    cfg = bench.training_config(["algo=mfq", "env=battle"])
    assert cfg.env.minimap
    assert p["env"].base_env.task.minimap
    assert p["data"]["red", "view"].shape[-3] == 7


def test_matrix_op_recorder_sees_forward_and_backward_products(bench):
    lin = torch.nn.Linear(3, 4)
    x = torch.randn(5, 3, requires_grad=True)
    calls = bench.record_matrix_ops(lambda: lin(x).sum().backward())
    ops = {op for op, _ in calls}
    # forward: addmm; backward: one mm for the input's gradient, one for the weight's
    assert ops == {torch.ops.aten.addmm.default, torch.ops.aten.mm.default}
    assert sum(n for (op, _), n in calls.items() if op is torch.ops.aten.mm.default) == 2
    assert bench.replay_seconds(calls, repeats=1) > 0


def test_floor_replays_less_than_the_measured_update(bench, monkeypatch, capsys):
    tiny = {"map_size": 16, "n_red": 3, "n_blue": 3}
    res = bench.measure("battle", 4, 2, 8, 1, tiny, floor=True)
    for m in res.values():
        assert 0 < m["update_matrix_s"] < m["update_s"]
        assert m["acting_matrix_s"] > 0
    monkeypatch.setattr(bench, "measure", lambda *a, **k: res)
    monkeypatch.setattr("sys.argv", ["bench_train.py", "--floor", "--batch-size", "8"])
    bench.main()
    out = capsys.readouterr().out
    assert "matrix products alone" in out
    share = next(line for line in out.splitlines() if "matrix share" in line).split()[-2:]
    assert all(0 < float(v) < 1 for v in share)


def test_floor_with_other_algos_is_a_usage_error(bench, monkeypatch, capsys):
    monkeypatch.setattr("sys.argv", ["bench_train.py", "--floor", "--algos", "pomfq,mfq"])
    with pytest.raises(SystemExit) as exit_info:
        bench.main()
    assert exit_info.value.code == 2
    assert "--floor compares gamfq and mfq only" in capsys.readouterr().err
