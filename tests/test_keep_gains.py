"""Training that keeps its gains: evaluation inside training, best.pt, the opponent pool."""

from __future__ import annotations

import random

import pytest
import torch
from conftest import TINY, compose_config
from tensordict import TensorDict

from gamfq_trl.evaluation.runs import load_run
from gamfq_trl.training import read_checkpoint, train
from gamfq_trl.training.episode_stats import read_episode_log
from gamfq_trl.training.opponent_pool import OpponentPool, SwitchablePolicy

SMALL = ["algo.hidden=16", "algo.gat_hidden=16"]
EVAL = ["train.eval_every=1", "train.eval_rounds=2", "train.eval_num_envs=2"]


def test_evaluation_runs_inside_training_and_best_is_kept(tmp_path):
    cfg = compose_config([*TINY, *SMALL, *EVAL])
    train(cfg, tmp_path / "run")
    records = read_episode_log(tmp_path / "run" / "episodes.jsonl")
    for rec in records:
        for opp in ("random", "chaser", "scripted"):  # the default ladder
            low, rate, high = (rec[f"eval/{opp}/{k}"] for k in ("win_low", "win_rate", "win_high"))
            assert 0.0 <= low <= rate <= high <= 1.0
            assert -4 <= rec[f"eval/{opp}/margin"] <= 4
            for key in ("attack_accuracy", "reach_use"):  # left out when undefined
                assert 0.0 <= rec.get(f"eval/{opp}/{key}", 0.0) <= 1.0
        for g in ("red", "blue"):  # per-episode attack diagnostics of training
            assert rec[f"{g}/attack_hits"] <= min(rec[f"{g}/attacks"], rec[f"{g}/reach_steps"])
            if rec[f"{g}/attacks"]:
                assert rec[f"{g}/attack_accuracy"] == rec[f"{g}/attack_hits"] / rec[f"{g}/attacks"]
    best = read_checkpoint(tmp_path / "run" / "checkpoints" / "best.pt")
    scores = [r["eval/score"] for r in records]
    assert best["counters"]["best_score"] == pytest.approx(max(scores))
    assert best["counters"]["best_episode"] == 1 + scores.index(max(scores))
    loaded = load_run(tmp_path / "run", which="best")
    assert set(loaded.agents) == {"red", "blue"}


def test_opponent_pool_plays_snapshots_and_is_checkpointed(tmp_path):
    pool = ["train.opponent_pool=2", "train.pool_every=1", "train.pool_probability=1.0"]
    cfg = compose_config([*TINY, *SMALL, *pool, "train.episodes=4"])
    train(cfg, tmp_path / "run")
    records = read_episode_log(tmp_path / "run" / "episodes.jsonl")
    assert records[0]["snapshot_opponent"] == ""  # no snapshot before the first episode ends
    assert {r["snapshot_opponent"] for r in records[1:]} <= {"red", "blue"}
    assert any(r["snapshot_opponent"] for r in records)
    state = read_checkpoint(tmp_path / "run" / "checkpoints" / "final.pt")
    assert all(1 <= len(s) <= 2 for s in state["pool"].values())


def test_switchable_policy_uses_the_snapshot_weights():
    live = torch.nn.Linear(3, 2)
    from tensordict.nn import TensorDictModule

    module = TensorDictModule(live, in_keys=["x"], out_keys=["y"])
    switch = SwitchablePolicy(module)
    pool = OpponentPool({"red": switch}, size=2, probability=1.0, rng=random.Random(0))
    pool.snapshot()
    with torch.no_grad():
        live.weight.add_(1.0)  # the live policy learns after the snapshot
    td = TensorDict({"x": torch.ones(1, 3)}, [1])
    assert pool.next_batch() == "red"
    snap_out = switch(td.clone())["y"]
    switch.use_snapshot = False
    live_out = switch(td.clone())["y"]
    torch.testing.assert_close(live_out - snap_out, torch.full((1, 2), 3.0))


def test_snapshot_explores_as_the_live_policy_does_now():
    # the snapshot copy once kept the exploration schedule's start (epsilon 1.0), so every
    # pool opponent played uniformly at random; it must follow the live selector's schedule
    from gamfq_trl.modules.exploration import BoltzmannActionSelector

    selector = BoltzmannActionSelector(
        group="red", temperature_start=0.0, temperature_end=0.0, epsilon_start=1.0, epsilon_end=0.0
    )
    switch = SwitchablePolicy(selector)
    q = torch.tensor([[[0.0, 3.0, 1.0], [2.0, 0.0, 1.0]]])
    td = TensorDict({"red": {"action_value": q, "mask": torch.ones(1, 2, dtype=torch.bool)}}, [1])
    switch.use_snapshot = True
    uniform = switch(td.clone())["red", "action_entropy"]
    torch.testing.assert_close(
        uniform, torch.full_like(uniform, float(torch.log(torch.tensor(3.0))))
    )
    selector.set_progress(1.0)  # the live policy is now greedy
    greedy = switch(td.clone())
    assert (greedy["red", "action_entropy"] == 0).all()
    assert greedy["red", "action"].tolist() == [[1, 0]]


@pytest.mark.parametrize(
    ("override", "pattern"),
    [
        ("train.eval_opponents=[foo]", "eval_opponents has 'foo'"),
        ("train.pool_probability=2.0", "pool_probability=2.0"),
        ("train.eval_rounds=1", "eval_rounds=1"),
        ("train.opponent_pool=-1", "opponent_pool=-1"),
    ],
)
def test_bad_keep_gains_options(tmp_path, override, pattern):
    cfg = compose_config([*TINY, override])
    with pytest.raises(ValueError, match=pattern):
        train(cfg, tmp_path / "run")


def _snapshot_run(tmp_path, name="lineage"):
    cfg = compose_config([*TINY, *SMALL, "train.snapshot_every=1"])
    train(cfg, tmp_path / name)
    return tmp_path / name


def test_pool_from_plays_other_runs_from_the_first_batch(tmp_path):
    other = _snapshot_run(tmp_path)
    cfg = compose_config(
        [
            *TINY,
            *SMALL,
            "seed=1",
            "train.pool_probability=1.0",
            f"train.pool_from=[{other}]",  # opponent_pool=0: only the other run's snapshots
        ]
    )
    train(cfg, tmp_path / "run")
    records = read_episode_log(tmp_path / "run" / "episodes.jsonl")
    assert records[0]["snapshot_opponent"] in {"red", "blue"}  # no own snapshot needed
    state = read_checkpoint(tmp_path / "run" / "checkpoints" / "final.pt")
    assert all(len(s) == 0 for s in state["pool"].values())  # fixed members are not saved


def test_pool_members_are_the_other_runs_target_weights(tmp_path):
    from gamfq_trl.training.pool_from import pool_checkpoints, pool_members
    from gamfq_trl.training.train import SelfPlayTraining

    other = _snapshot_run(tmp_path)
    files = pool_checkpoints([other, other / "checkpoints" / "final.pt"])
    assert [f.name for f in files] == ["ep00001.pt", "ep00002.pt", "final.pt"]
    cfg = compose_config([*TINY, *SMALL, "seed=1"])
    run = SelfPlayTraining(cfg, tmp_path / "run")
    members = pool_members(files, lambda: run._fresh_agents(torch.device("cpu")), "battle", "gamfq")
    assert {g: len(m) for g, m in members.items()} == {"red": 3, "blue": 3}
    saved = read_checkpoint(files[-1])["groups"]["red"]["loss"]
    policy = members["red"][-1]
    online = [k for k in saved if k.startswith("q_network_params.")]
    assert online
    matched = 0
    for key, value in policy.items():  # every network weight the policy holds is the target's
        for k in online:
            suffix = k[len("q_network_params.") :]
            if key.endswith(suffix) and value.shape == saved[k].shape:
                torch.testing.assert_close(value, saved["target_" + k])
                assert not torch.equal(saved[k], saved["target_" + k])
                matched += 1
                break
    assert matched


@pytest.mark.parametrize(
    ("change", "pattern"),
    [
        ("path", "pool_from has '.*nowhere': expected a .pt checkpoint or a run directory"),
        ("algo", "is a mfq run on battle; this run trains gamfq on battle"),
        ("shape", "networks do not fit this run's"),
    ],
)
def test_bad_pool_from(tmp_path, change, pattern):
    other = _snapshot_run(tmp_path)
    entry, overrides = other, list(SMALL)
    if change == "path":
        entry = tmp_path / "nowhere"
    elif change == "algo":
        state = read_checkpoint(other / "checkpoints" / "final.pt")
        state["config"]["algo"]["name"] = "mfq"
        entry = tmp_path / "mfq.pt"
        torch.save(state, entry)
    else:
        overrides = ["algo.hidden=8", "algo.gat_hidden=16"]
    cfg = compose_config([*TINY, *overrides, f"train.pool_from=[{entry}]"])
    with pytest.raises(ValueError, match=pattern):
        train(cfg, tmp_path / "run")
    assert not (tmp_path / "run" / "checkpoints" / "last.pt").exists()


def test_a_pool_run_resumed_without_the_pool_plays_the_live_policies(tmp_path):
    from gamfq_trl.training.train import SelfPlayTraining

    other = _snapshot_run(tmp_path)
    pool = ["train.pool_probability=1.0", f"train.pool_from=[{other}]", "seed=1"]
    train(compose_config([*TINY, *SMALL, *pool]), tmp_path / "run")
    saved = read_checkpoint(tmp_path / "run" / "checkpoints" / "last.pt")
    assert any(a["use_snapshot"] for a in saved["run"]["acting"].values())
    resumed = SelfPlayTraining(
        compose_config(
            [*TINY, *SMALL, "seed=1", "train.episodes=3", f"train.resume={tmp_path / 'run'}"]
        ),
        tmp_path / "ignored",
    )
    assert resumed.pool is None
    assert not any(p.use_snapshot for p in resumed.acting.values())
