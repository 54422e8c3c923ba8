"""One network for both self-play teams (``train.shared_network``): the swap, acting for the
second group, the shared buffer and the symmetric-groups check."""

from __future__ import annotations

import pytest
import torch
from conftest import TINY, compose_config
from tensordict import TensorDict

from gamfq_trl.algorithms import build_agent
from gamfq_trl.envs import make_env
from gamfq_trl.training import train
from gamfq_trl.training.episode_stats import read_episode_log
from gamfq_trl.training.sharing import share_network, swap_groups

MFQ = {"hidden": 16, "recurrent": False}


def test_swap_groups_swaps_root_and_next_without_copying():
    a, b = torch.zeros(3, 2), torch.ones(3, 2)
    td = TensorDict(
        {"red": {"x": a}, "blue": {"x": b}, "next": {"red": {"r": a}, "blue": {"r": b}}}, [3]
    )
    out = swap_groups(td, "red", "blue")
    assert out["red", "x"] is b and out["blue", "x"] is a
    assert out["next", "red", "r"] is b and out["next", "blue", "r"] is a
    assert td["red", "x"] is a  # the input is untouched


@pytest.mark.parametrize("recurrent", [False, True])
def test_second_group_acts_with_the_first_groups_network(recurrent):
    env = make_env(task="battle", n_red=4, n_blue=4, map_size=16, seed=0)
    opts = {**MFQ, "recurrent": recurrent}
    agents = {g: build_agent("mfq", env, g, opts) for g in env.group_names}
    agents = share_network(agents, env)
    red, blue = agents["red"], agents["blue"]
    assert blue.shared_with == "red" and blue.loss is red.loss
    td = env.reset()
    if recurrent:
        for g in ("red", "blue"):
            for k in ("lstm_h", "lstm_c"):
                td.set((g, k), torch.randn(1, 4, 16))
    td["blue", "observation"] = torch.randn_like(td["blue", "observation"])
    out = blue.policy(td.clone())
    # the owner's network run on blue's entries placed under "red" gives the same Q values
    ref = red.value_network(swap_groups(td.clone(), "red", "blue"))
    torch.testing.assert_close(out["blue", "action_value"], ref["red", "action_value"])
    own = red.value_network(td.clone())["red", "action_value"]
    assert not torch.equal(out["blue", "action_value"], own)
    if recurrent:
        torch.testing.assert_close(out["next", "blue", "lstm_h"], ref["next", "red", "lstm_h"])


def test_asymmetric_groups_are_refused():
    env = make_env(task="predator_prey", n_predator=4, n_prey=4, map_size=16, seed=0)
    agents = {g: build_agent("mfq", env, g, MFQ) for g in env.group_names}
    with pytest.raises(ValueError, match="symmetric groups"):
        share_network(agents, env)


def test_shared_training_fills_one_buffer_from_both_teams(tmp_path):
    over = ["algo=mfq", "algo.hidden=16", "train.replay_ratio=2"]
    solo_run = _train(tmp_path / "solo", [*over, "train.shared_network=false"])
    solo = read_episode_log(solo_run / "episodes.jsonl")
    shared = read_episode_log(
        _train(tmp_path / "shared", [*over, "train.shared_network=true"]) / "episodes.jsonl"
    )
    # one network: twice the buffer entries per world step, so twice the mini-batches,
    # and the losses are logged once, under the owner
    assert shared[-1]["updates"] == 2 * solo[-1]["updates"]
    assert "red/loss" in shared[-1] and "blue/loss" not in shared[-1]
    assert "blue/loss" in solo[-1]


def test_shared_network_default_follows_the_task():
    from gamfq_trl.training.train import use_shared_network

    assert use_shared_network(compose_config(["env=battle"]))
    assert use_shared_network(compose_config(["env=battle_gathering"]))
    assert not use_shared_network(compose_config(["env=predator_prey"]))
    assert use_shared_network(compose_config(["env=battle", "train.opponent_pool=2"]))


def test_shared_network_learns_from_the_live_side_against_a_snapshot(tmp_path):
    pool = ["train.opponent_pool=2", "train.pool_every=1", "train.pool_probability=1.0"]
    over = ["algo=mfq", "algo.hidden=16", "train.shared_network=true", "train.episodes=6"]
    run = _train(tmp_path / "run", [*over, *pool])
    records = read_episode_log(run / "episodes.jsonl")
    # episode 1 is self-play: both teams' 10 world steps per batch enter the one buffer, so
    # 2 x 10 entries x replay ratio 2 / batch 4 = 10 updates per batch, 2 batches per episode
    assert records[0]["snapshot_opponent"] == "" and records[0]["updates"] == 20
    # afterwards every batch is played against a snapshot: only the live side's 10 entries,
    # 5 updates per batch, whichever side the snapshot plays, the owner's ("red") included
    sides = {r["snapshot_opponent"] for r in records[1:]}
    assert sides == {"red", "blue"}
    steps = [b["updates"] - a["updates"] for a, b in zip(records, records[1:], strict=False)]
    assert steps == [10] * (len(records) - 1)


def _train(run_dir, extra):
    train(compose_config([*TINY, *extra]), run_dir)
    return run_dir


# POMFQ samples its mean action from the Dirichlet even when greedy: only its deterministic
# entries (the embedding, the next Dirichlet counts) can match between the two ways
POMFQ_SAMPLED = ("mean_action", "action_value", "action", "action_entropy")


@pytest.mark.parametrize(
    ("algo", "opts", "sampled"),
    [
        ("mfq", {**MFQ, "recurrent": True}, ()),
        ("gamfq", {"hidden": 16}, ()),
        ("pomfq", {"hidden": 16}, POMFQ_SAMPLED),
    ],
)
def test_joint_acting_matches_one_call_per_group(algo, opts, sampled):
    """Both groups of a shared network in one pass act as two separate calls do (greedy, so
    no noise), on 2 worlds; with a snapshot playing one group it falls back to two calls."""
    from tensordict.nn import TensorDictSequential
    from tensordict.nn.probabilistic import set_interaction_type
    from torchrl.envs import Compose, TransformedEnv

    from gamfq_trl.training.opponent_pool import SwitchablePolicy
    from gamfq_trl.training.sharing import JointActing, acting_policy

    torch.manual_seed(0)
    env = make_env(task="battle", n_red=4, n_blue=4, map_size=16, seed=0, num_envs=2)
    agents = share_network({g: build_agent(algo, env, g, opts) for g in env.group_names}, env)
    acting = {g: SwitchablePolicy(a.policy) for g, a in agents.items()}
    joint = acting_policy(acting, agents)
    assert isinstance(joint, JointActing)
    sequential = TensorDictSequential(*acting.values())
    primers = [p.clone() for a in agents.values() for p in a.primers]
    td = (TransformedEnv(env, Compose(*primers)) if primers else env).reset()
    for g in env.group_names:  # different inputs per group and world
        td[g, "observation"] = torch.randn_like(td[g, "observation"])
        if opts.get("recurrent"):
            for k in ("lstm_h", "lstm_c"):
                td[g, k] = torch.randn(2, 4, 16)
    with torch.no_grad():
        for v in acting["blue"].frozen.state_dict().values():
            if v.is_floating_point():
                v.add_(0.5 * torch.randn_like(v))
        for snapshot in (False, True):
            acting["blue"].use_snapshot = snapshot
            with set_interaction_type("deterministic"):
                got, want = joint(td.clone()), sequential(td.clone())
            keys = [k for k in sequential.out_keys if k in want.keys(True, True)]
            keys = [k for k in keys if k[-1] not in sampled]
            assert len(keys) >= 4
            for key in keys:
                torch.testing.assert_close(got[key], want[key], msg=str(key))
            assert not torch.equal(got["red", "action_value"], got["blue", "action_value"])


def test_joint_acting_refuses_a_policy_reading_other_groups():
    from tensordict.nn import TensorDictModule

    from gamfq_trl.training.opponent_pool import SwitchablePolicy
    from gamfq_trl.training.sharing import JointActing

    peek = TensorDictModule(torch.nn.Identity(), [("blue", "x")], [("red", "y")])
    with pytest.raises(ValueError, match="only 'red' entries"):
        JointActing({"red": SwitchablePolicy(peek), "blue": SwitchablePolicy(peek)}, "red", "blue")


@pytest.mark.parametrize("joint", [False, True])
def test_train_joint_acting_option_picks_the_collector_policy(tmp_path, joint):
    from tensordict.nn import TensorDictSequential

    from gamfq_trl.training.sharing import JointActing
    from gamfq_trl.training.train import SelfPlayTraining

    shared = ["train.shared_network=true", f"train.joint_acting={str(joint).lower()}"]
    cfg = compose_config([*TINY, "algo.hidden=16", "algo.gat_hidden=16", *shared])
    run = SelfPlayTraining(cfg, tmp_path / "run")
    policy = run.collector.policy
    assert isinstance(policy, JointActing if joint else TensorDictSequential)
    assert run.run()["episode"] == 2  # the tiny run trains through either policy
