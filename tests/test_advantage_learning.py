"""``algo.advantage_learning``: the action-gap term of the TD target (Bellemare et al. 2016)."""

from __future__ import annotations

import pytest
import torch
from conftest import TINY, compose_config, tiny
from tensordict import TensorDict
from tensordict.nn import TensorDictSequential

from gamfq_trl.modules import MeanActionAggregator, QHead
from gamfq_trl.objectives import MeanFieldDQNLoss

G, N, K, A = "red", 4, 3, 5


def _batch(seed: int = 0) -> TensorDict:
    gen = torch.Generator().manual_seed(seed)

    def step() -> dict[str, torch.Tensor]:
        return {
            "observation": torch.randn(8, N, 6, generator=gen),
            "prev_action": torch.eye(A)[torch.randint(A, (8, N), generator=gen)],
            "neighbor_index": torch.randint(N, (8, N, K), generator=gen),
            "neighbor_mask": torch.ones(8, N, K, dtype=torch.bool),
            "mask": torch.ones(8, N, dtype=torch.bool),
        }

    return TensorDict(
        {
            G: {**step(), "action": torch.randint(A, (8, N), generator=gen)},
            "next": {
                G: {
                    **step(),
                    "reward": torch.randn(8, N, 1, generator=gen),
                    "terminated": torch.zeros(8, N, 1, dtype=torch.bool),
                }
            },
        },
        [8],
    )


def _online_values(loss: MeanFieldDQNLoss, td: TensorDict) -> tuple[torch.Tensor, torch.Tensor]:
    """The online values of the taken actions ``[*B, n, 1]`` and of all actions."""
    with torch.no_grad():
        q = loss._run_network(td.clone(), loss.q_network_params)[G, "action_value"]
    return q.gather(-1, td[G, "action"].unsqueeze(-1)), q


@pytest.mark.parametrize("target", ["double", "boltzmann", "max"])
def test_target_moves_down_by_alpha_times_the_action_gap(target):
    torch.manual_seed(0)
    net = TensorDictSequential(
        MeanActionAggregator(group=G),
        QHead(state_dim=6, n_actions=A, group=G, state_key=(G, "observation")),
    )
    loss = MeanFieldDQNLoss(net, group=G, target=target, temperature=0.5)
    td = _batch()
    plain = loss(td.clone())["target_mean"]
    chosen, q = _online_values(loss, td)
    gap = q.max(-1, keepdim=True).values - chosen  # >= 0, 0 where the greedy action was taken
    loss.advantage_learning = 0.75
    shifted = loss(td.clone())["target_mean"]
    torch.testing.assert_close(shifted, plain - 0.75 * gap.mean())
    assert (gap > 0).any() and (gap == 0).any()  # the batch has greedy and other actions


def test_greedy_actions_keep_their_target_and_others_are_lowered():
    torch.manual_seed(1)
    net = TensorDictSequential(
        MeanActionAggregator(group=G),
        QHead(state_dim=6, n_actions=A, group=G, state_key=(G, "observation")),
    )
    td = _batch(seed=1)
    plain = MeanFieldDQNLoss(net, group=G, target="double")
    _, q = _online_values(plain, td)
    greedy = td.clone()
    greedy[G, "action"] = q.argmax(-1)
    other = td.clone()
    other[G, "action"] = q.argmin(-1)
    gapped = MeanFieldDQNLoss(net, group=G, target="double", advantage_learning=0.5)
    gapped.load_state_dict(plain.state_dict())
    for name, batch in (("greedy", greedy), ("other", other)):
        a, b = plain(batch.clone())["target_mean"], gapped(batch.clone())["target_mean"]
        if name == "greedy":
            torch.testing.assert_close(a, b)
        else:
            assert b < a - 1e-3


def test_loss_rejects_a_coefficient_outside_zero_one():
    net = QHead(state_dim=6, n_actions=A, group=G, state_key=(G, "observation"), mean_action=False)
    for bad in (1.0, -0.1):
        with pytest.raises(ValueError, match=rf"advantage_learning={bad}"):
            MeanFieldDQNLoss(net, group=G, advantage_learning=bad)


def test_options_reach_each_groups_loss_and_bad_ones_fail_before_training(tmp_path):
    from gamfq_trl.algorithms import build_agent
    from gamfq_trl.envs import make_env
    from gamfq_trl.training.train import algo_options, env_options, train

    cfg = compose_config(
        [*tiny("predator_prey"), "+algo.group_advantage_learning.prey=0.9", "algo.hidden=16"]
    )
    env = make_env(**env_options(cfg))
    options = algo_options(cfg)
    losses = {g: build_agent("gamfq", env, g, options).loss for g in ("predator", "prey")}
    assert {g: loss.advantage_learning for g, loss in losses.items()} == {
        "predator": 0.0,
        "prey": 0.9,
    }
    cfg = compose_config([*TINY, "algo=mfq", "algo.advantage_learning=0.5", "algo.hidden=16"])
    agent = build_agent(
        "mfq",
        make_env(task="battle", map_size=16, n_red=3, n_blue=3, view_grid=True),
        "red",
        algo_options(cfg),
    )
    assert agent.loss.advantage_learning == 0.5

    with pytest.raises(ValueError, match=r"algo.advantage_learning=1.0 .*\[0, 1\)"):
        train(compose_config([*TINY, "algo.advantage_learning=1.0"]), tmp_path / "a")
    with pytest.raises(
        ValueError, match=r"algo.advantage_learning=0.5 is not allowed with algo=mfac"
    ):
        train(compose_config([*TINY, "algo=mfac", "algo.advantage_learning=0.5"]), tmp_path / "b")
    with pytest.raises(ValueError, match=r"group_advantage_learning names \['wolf'\]"):
        train(compose_config([*TINY, "+algo.group_advantage_learning.wolf=0.5"]), tmp_path / "c")
    shared = [*TINY, "train.shared_network=true", "+algo.group_advantage_learning.red=0.5"]
    with pytest.raises(ValueError, match=r"group_advantage_learning=.*shared by both groups"):
        train(compose_config(shared), tmp_path / "d")
    assert not any((tmp_path / d).exists() and any((tmp_path / d).iterdir()) for d in "abcd")


def test_a_tiny_run_trains_with_it_and_records_it(tmp_path):
    from gamfq_trl.training import read_checkpoint, train

    cfg = compose_config([*TINY, "algo=mfq", "algo.hidden=16", "algo.advantage_learning=0.9"])
    train(cfg, tmp_path / "run")
    state = read_checkpoint(tmp_path / "run" / "checkpoints" / "final.pt")
    assert state["config"]["algo"]["advantage_learning"] == 0.9


def test_per_group_reads_each_groups_override_else_the_shared_value():
    from gamfq_trl.algorithms.base import QAlgorithmConfig, make_selector, per_group

    cfg = QAlgorithmConfig(
        gamma=0.9,
        group_gamma={"prey": 0.5},
        epsilon_end=0.05,
        group_epsilon_end={"prey": 0.3},
        advantage_learning=0.1,
        group_advantage_learning={"prey": 0.9},
    )
    for name, shared, prey in (
        ("gamma", 0.9, 0.5),
        ("epsilon_end", 0.05, 0.3),
        ("advantage_learning", 0.1, 0.9),
    ):
        assert per_group(cfg, name, "prey") == pytest.approx(prey)
        assert per_group(cfg, name, "predator") == pytest.approx(shared)
    # the selector's (temperature_start, temperature_end, epsilon_start, epsilon_end)
    assert make_selector("prey", cfg).schedule[3] == pytest.approx(0.3)
    assert make_selector("predator", cfg).schedule[3] == pytest.approx(0.05)
