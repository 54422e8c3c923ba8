"""The modules and the loss as a library: torchrl conventions, clear errors, and GAMFQ built
on a stock MAgent2 PettingZoo env from public names only (nothing from ``examples/``)."""

from __future__ import annotations

import math
import re

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictSequential
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import PettingZooWrapper, TransformedEnv
from torchrl.modules.utils import get_primers_from_module
from torchrl.objectives import SoftUpdate, ValueEstimators

from gamfq_trl.modules import (
    BoltzmannActionSelector,
    GATScheduler,
    HardAttention,
    MeanActionAggregator,
    MessageEncoder,
    MultiAgentLSTM,
    ObservationEncoder,
    QHead,
    boltzmann_probs,
)
from gamfq_trl.objectives import MeanFieldDQNLoss
from gamfq_trl.transforms import mean_field_transforms, n_actions_of

G, N, K, A = "red", 4, 3, 5


def _step(batch: int = 6, k: int = K) -> dict[str, torch.Tensor]:
    return {
        "observation": torch.randn(batch, N, 6),
        "prev_action": torch.eye(A)[torch.randint(A, (batch, N))],
        "neighbor_index": torch.randint(N, (batch, N, k)),
        "neighbor_mask": torch.rand(batch, N, k) > 0.3,
        "mask": torch.rand(batch, N) > 0.2,
    }


def _transitions(batch: int = 6, discount: bool = False) -> TensorDict:
    nxt = {
        **_step(batch),
        "reward": torch.randn(batch, N, 1),
        "terminated": torch.rand(batch, N, 1) > 0.7,
    }
    if discount:
        nxt["discount"] = 0.9 ** torch.randint(1, 4, (batch, N, 1)).float()
    return TensorDict(
        {G: {**_step(batch), "action": torch.randint(A, (batch, N))}, "next": {G: nxt}}
    )


def _qnet() -> TensorDictSequential:
    return TensorDictSequential(
        MeanActionAggregator(group=G),
        QHead(state_dim=6, n_actions=A, group=G, state_key=(G, "observation")),
    )


# ---------------------------------------------------------------------------------------------
# the loss: torchrl's value estimator, out_keys, the temperature, the unchanged numerics
# ---------------------------------------------------------------------------------------------


def _inline_target(loss: MeanFieldDQNLoss, td: TensorDict) -> torch.Tensor:
    """The target as the loss computed it before it used torchrl's TD(0) estimator."""
    nxt = td["next"]
    with torch.no_grad():
        tq = loss._q_values(nxt, loss.target_q_network_params)
        if loss.target == "max":
            value = tq.max(-1, keepdim=True).values
        else:
            q = loss._q_values(nxt, loss.q_network_params)
            t = loss.temperature if loss.target == "boltzmann" else 0.0
            value = (boltzmann_probs(q, t, relative=True) * tq).sum(-1, keepdim=True)
        reward = nxt[G, "reward"] * loss.reward_scale
        not_terminal = 1.0 - nxt[G, "terminated"].to(reward.dtype)
        discount = nxt.get((G, "discount"), None)
        discount = loss.gamma if discount is None else discount
        return reward + discount * not_terminal * value


@pytest.mark.parametrize("target", ["boltzmann", "double", "max"])
@pytest.mark.parametrize("discount", [False, True])
def test_loss_target_is_torchrl_td0_and_unchanged(target, discount):
    torch.manual_seed(0)
    loss = MeanFieldDQNLoss(_qnet(), group=G, target=target, reward_scale=0.01, temperature=0.5)
    with torch.no_grad():  # target and online networks differ
        for p in loss.target_q_network_params.values(True, True):
            p.add_(0.1)
    td = _transitions(discount=discount)
    expected = _inline_target(loss, td)
    out = loss(td.clone())
    assert loss.value_type == ValueEstimators.TD0
    mask = td[G, "mask"].unsqueeze(-1)
    assert torch.equal(out["target_mean"], (expected * mask).sum() / mask.sum().clamp_min(1))


def test_loss_value_estimator_out_keys_and_selector_temperature():
    selector = BoltzmannActionSelector(group=G, temperature_start=1.0, temperature_end=0.1)
    loss = MeanFieldDQNLoss(_qnet(), group=G, selector=selector, gate_prior_coef=0.1)
    assert loss.out_keys == ["loss", "mean_q", "target_mean", "loss_gate_prior"]
    selector.set_progress(1.0)
    assert loss.temperature == pytest.approx(0.1)  # follows the selector, no syncing
    with pytest.raises(ValueError, match="follows its selector"):
        loss.temperature = 2.0
    loss.make_value_estimator(gamma=0.8)
    assert loss.gamma == 0.8 and float(loss.value_estimator.gamma) == pytest.approx(0.8)
    assert not any("value_estimator" in k for k in loss.state_dict())  # checkpoints unchanged
    with pytest.raises(NotImplementedError, match="TD0 only"):
        loss.make_value_estimator(ValueEstimators.TDLambda)


# ---------------------------------------------------------------------------------------------
# one-line errors: neighbour padding, K = 0, a missing mask
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("pad", "pattern"),
    [(-1, r"outside \[0, 4\).*not -1 or n"), (N, r"outside \[0, 4\)"), ("k0", "K = 0")],
)
@pytest.mark.parametrize("module", ["mean_action", "gat", "hard_attention"])
def test_bad_neighbor_index_is_one_line_error(pad, pattern, module):
    td = TensorDict({G: _step(k=0 if pad == "k0" else K)}, [6])
    if pad != "k0":
        td[G, "neighbor_index"][2, 1, -1] = pad
    td[G, "message"] = torch.randn(6, N, 8)
    td[G, "node_feature"] = torch.randn(6, N, 8)
    mod = {
        "mean_action": MeanActionAggregator(group=G),
        "gat": GATScheduler(8, 8, heads=2, group=G),
        "hard_attention": HardAttention(8, 8, group=G),
    }[module]
    with pytest.raises(ValueError, match=pattern) as err:
        mod(td)
    assert "\n" not in str(err.value)


def test_selector_without_mask_is_one_line_error():
    td = TensorDict({G: {"action_value": torch.randn(2, N, A)}}, [2])
    with pytest.raises(ValueError, match="use_mask=True") as err:
        BoltzmannActionSelector(group=G)(td)
    assert "\n" not in str(err.value)


def test_lstm_primer_is_torchrl_discoverable():
    lstm = MultiAgentLSTM(8, 16, group=G, n_agents=N)
    primer = get_primers_from_module(TensorDictSequential(lstm), warn=False)
    assert primer.primers[G, "lstm_h"].shape == (N, 16)
    with pytest.raises(ValueError, match="needs n_agents"):
        MultiAgentLSTM(8, 16, group=G).make_tensordict_primer()


# ---------------------------------------------------------------------------------------------
# GAMFQ on a stock MAgent2 env with the public transforms and torchrl's Collector
# ---------------------------------------------------------------------------------------------


def test_gamfq_on_stock_magent2_with_torchrl_collector():
    """battle_v4 through PettingZooWrapper + gamfq_trl.transforms; the collector finds the
    LSTM primers itself (``auto_register_policy_transforms=True``); a few replayed updates of
    each group's MeanFieldDQNLoss with SoftUpdate change the parameters, losses stay finite."""
    from magent2.environments import battle_v4

    torch.manual_seed(0)
    map_size, hidden = 15, 16
    pz = battle_v4.parallel_env(map_size=map_size, max_cycles=30, minimap_mode=True)
    base = PettingZooWrapper(pz, use_mask=True, done_on_any=False)
    base.set_seed(0)
    env = TransformedEnv(
        base, mean_field_transforms(base, radius=6, max_neighbors=4, map_size=map_size)
    )
    n_actions = n_actions_of(base)
    policies, losses, optims, updaters = [], {}, {}, {}
    for g, agents in base.group_map.items():
        view_shape = tuple(env.observation_spec[g, "view"].shape[-3:])
        net = TensorDictSequential(
            ObservationEncoder(
                n_actions[g],
                hidden,
                group=g,
                view_shape=view_shape,
                view_encoder="conv",
                in_keys=[(g, "prev_action"), (g, "view")],
            ),
            MultiAgentLSTM(hidden, hidden, group=g, n_agents=len(agents)),
            MessageEncoder(hidden, hidden, group=g),
            GATScheduler(hidden, hidden, heads=2, group=g),
            HardAttention(hidden, hidden, group=g),
            MeanActionAggregator(group=g, gate_key=(g, "gate")),
            QHead(hidden, n_actions[g], hidden, group=g),
        )
        selector = BoltzmannActionSelector(group=g, temperature_start=1.0, epsilon_start=0.3)
        policies.append(TensorDictSequential(net, selector))
        losses[g] = MeanFieldDQNLoss(net, group=g, selector=selector)
        optims[g] = torch.optim.Adam(losses[g].parameters(), lr=1e-3)
        updaters[g] = SoftUpdate(losses[g], tau=0.1)
    before = {g: [p.detach().clone() for p in loss.parameters()] for g, loss in losses.items()}
    policy = TensorDictSequential(*policies)
    collector = Collector(
        env,
        policy,
        frames_per_batch=20,
        total_frames=60,
        auto_register_policy_transforms=True,
    )
    keys = sorted({k for loss in losses.values() for k in loss.in_keys}, key=str)
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(1000), batch_size=8)
    history = []
    for i, batch in enumerate(collector):
        if i == 0:  # the collector added the LSTM primers: zero states after the reset
            assert (batch["red", "lstm_h"][0] == 0).all() and (batch["red", "lstm_h"] != 0).any()
        buffer.extend(batch.reshape(-1).select(*keys, strict=False))
        sample = buffer.sample()
        for g, loss in losses.items():
            out = loss(sample)
            total = sum(out[k] for k in loss.out_keys if k.startswith("loss"))
            optims[g].zero_grad()
            total.backward()
            optims[g].step()
            updaters[g].step()
            history.append(float(total.detach()))
    collector.shutdown()
    env.close()
    assert len(history) == 6 and all(math.isfinite(v) for v in history)
    for g, loss in losses.items():
        change = sum(
            float((p.detach() - q).abs().sum()) for p, q in zip(loss.parameters(), before[g])
        )
        assert change > 0, g


@pytest.mark.parametrize("algo", ["gamfq", "mfac"])
def test_checkpoint_keys_name_the_modules(algo):
    """Parameter keys name the module they belong to (``...gat.module.att_self``), not its
    position in the sequence (``...module.3.module.att_self``)."""
    from gamfq_trl.algorithms import build_agent
    from gamfq_trl.envs import make_env

    env = make_env("battle", n_red=4, n_blue=4, map_size=16, max_steps=20)
    agent = build_agent(algo, env, "red", {"hidden": 8, "recurrent": True})
    keys = list(agent.loss.state_dict())
    names = ["encoder", "lstm", "q_head"]
    names += ["message", "gat", "hard_attention"] if algo == "gamfq" else ["actor_head"]
    for name in names:
        assert any(f"_params.module.{name}.module." in k for k in keys), (name, keys)
    assert not [k for k in keys if re.search(r"_params\.module\.\d+\.", k)], keys
    policy_keys = list(agent.policy.state_dict())
    assert any(k.startswith("module.value_network.module.encoder.") for k in policy_keys)
