"""``train.eval_weights``: playing with the target network's (Polyak-averaged) weights."""

from __future__ import annotations

import pytest
import torch
from conftest import TINY, compose_config

from gamfq_trl.algorithms import build_agent
from gamfq_trl.envs import make_env
from gamfq_trl.evaluation.runs import RunError, load_run
from gamfq_trl.training import read_checkpoint, train
from gamfq_trl.training.weights import has_target_weights, load_target_weights, target_weights

EVAL = ["train.eval_every=1", "train.eval_rounds=2", "train.eval_num_envs=2"]
SMALL = ["algo.hidden=16", "algo.gat_hidden=16"]


def _agent_with_distinct_target():
    env = make_env(task="battle", n_red=4, n_blue=4, map_size=16, seed=0)
    agent = build_agent("gamfq", env, "red", {"hidden": 16, "gat_hidden": 16})
    with torch.no_grad():  # the target drifts away from the online weights
        for _, v in agent.loss.target_q_network_params.items(True, True):
            v.add_(0.1 * torch.randn_like(v))
    return env, agent


def _q(agent, td):
    return agent.value_network(td.clone())["red", "action_value"].clone()


def test_target_weights_play_the_target_network_and_restore_the_online_one():
    env, agent = _agent_with_distinct_target()
    td = env.reset()
    online_q = _q(agent, td)
    with target_weights({"red": agent}):
        inside = _q(agent, td)
    assert not torch.equal(inside, online_q)
    torch.testing.assert_close(_q(agent, td), online_q, rtol=0, atol=0)  # restored exactly
    load_target_weights({"red": agent})
    torch.testing.assert_close(_q(agent, td), inside, rtol=0, atol=0)
    assert has_target_weights(agent)


def test_load_run_follows_the_runs_setting_and_the_override(tmp_path):
    train(compose_config([*TINY, *SMALL, "train.eval_weights=target"]), tmp_path / "run")
    state = read_checkpoint(tmp_path / "run" / "checkpoints" / "final.pt")
    loss = state["groups"]["red"]["loss"]
    key = next(k for k in loss if k.startswith("q_network_params"))
    assert not torch.equal(loss[key], loss[f"target_{key}"])  # training moved them apart
    default = load_run(tmp_path / "run")
    online = load_run(tmp_path / "run", weights="online")
    assert default.weights == "target" and online.weights == "online"
    param = dict(default.agents["red"].loss.named_parameters())
    torch.testing.assert_close(param[key], loss[f"target_{key}"], rtol=0, atol=0)
    online_param = dict(online.agents["red"].loss.named_parameters())[key]
    torch.testing.assert_close(online_param, loss[key], rtol=0, atol=0)
    with pytest.raises(RunError, match="weights='best' is not allowed"):
        load_run(tmp_path / "run", weights="best")


def test_evaluating_with_target_weights_leaves_training_unchanged(tmp_path):
    finals = {}
    for weights in ("online", "target"):
        cfg = compose_config([*TINY, *SMALL, *EVAL, f"train.eval_weights={weights}"])
        train(cfg, tmp_path / weights)
        finals[weights] = read_checkpoint(tmp_path / weights / "checkpoints" / "final.pt")
    for g in ("red", "blue"):
        a, b = (finals[w]["groups"][g]["loss"] for w in ("online", "target"))
        for k in a:
            torch.testing.assert_close(a[k], b[k], rtol=0, atol=0)


def test_bad_eval_weights_is_one_line_error(tmp_path):
    with pytest.raises(ValueError, match="train.eval_weights='avg' is not allowed"):
        train(compose_config([*TINY, "train.eval_weights=avg"]), tmp_path / "run")


def test_average_last_writes_the_mean_of_the_last_snapshots(tmp_path):
    over = ["train.episodes=3", "train.snapshot_every=1", "train.average_last=2"]
    train(compose_config([*TINY, *SMALL, *over]), tmp_path / "run")
    ckpts = tmp_path / "run" / "checkpoints"
    avg = read_checkpoint(ckpts / "averaged.pt")
    two, three = (read_checkpoint(ckpts / f"ep0000{i}.pt") for i in (2, 3))
    assert avg["averaged_from"] == ["ep00002", "ep00003"]
    moved = 0
    for key, value in avg["groups"]["red"]["loss"].items():
        a, b = two["groups"]["red"]["loss"][key], three["groups"]["red"]["loss"][key]
        if value.is_floating_point():
            torch.testing.assert_close(value, (a + b) / 2)
            moved += int(not torch.equal(a, b))
    assert moved > 0  # the snapshots differ, so the mean is a new network
    assert avg["groups"]["red"]["optimizer"] is None
    played = load_run(tmp_path / "run", which="averaged")
    assert played.which == "averaged" and set(played.agents) == {"red", "blue"}


def test_average_snapshots_cli_errors_and_writes(tmp_path, capsys):
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "scripts" / "average_snapshots.py"
    spec = importlib.util.spec_from_file_location("average_snapshots", path)
    cli = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(cli)
    assert cli.main([str(tmp_path / "nothing")]) == 2
    assert "no checkpoints/ folder" in capsys.readouterr().err
    train(compose_config([*TINY, *SMALL]), tmp_path / "run")  # no snapshots
    assert cli.main([str(tmp_path / "run")]) == 2
    assert "no snapshots" in capsys.readouterr().err
    train(compose_config([*TINY, *SMALL, "train.snapshot_every=1"]), tmp_path / "snap")
    assert cli.main([str(tmp_path / "snap"), "--last", "2"]) == 0
    assert read_checkpoint(tmp_path / "snap" / "checkpoints" / "averaged.pt")["averaged_from"] == [
        "ep00001",
        "ep00002",
    ]


def test_average_last_needs_snapshots(tmp_path):
    with pytest.raises(ValueError, match="train.average_last=2 averages snapshots"):
        train(
            compose_config([*TINY, "train.average_last=2", "train.snapshot_every=0"]),
            tmp_path / "run",
        )


def test_a_run_without_snapshots_writes_no_average(tmp_path):
    train(compose_config([*TINY, *SMALL]), tmp_path / "run")  # 2 episodes < snapshot_every
    assert not (tmp_path / "run" / "checkpoints" / "averaged.pt").exists()
    assert (tmp_path / "run" / "checkpoints" / "final.pt").exists()
