"""The loss's online pass on ``s'`` can take the target pass's draw of the next mean action
(``MeanFieldDQNLoss(share_next_mean_action=True)``): it then skips the modules that only serve
the mean action (GAMFQ's message, GAT and hard attention). MFQ always does (the same loss);
GAMFQ only with ``algo.share_next_mean_action=true`` (off by default: it learned slower)."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictSequential

from gamfq_trl.algorithms import GroupAgent, build_agent
from gamfq_trl.envs import make_env
from gamfq_trl.objectives.mean_field_dqn import value_given

G = "red"


def rollout(algo: str, steps: int = 8, **opts) -> tuple[dict[str, GroupAgent], TensorDictBase]:
    """``steps`` acting steps of both groups on a tiny battle, and the agents."""
    env = make_env("battle", n_red=4, n_blue=4, map_size=16, max_steps=20, seed=0)
    torch.manual_seed(0)
    agents = {g: build_agent(algo, env, g, {"hidden": 16, **opts}) for g in ("red", "blue")}
    policy = TensorDictSequential(*[a.policy for a in agents.values()])
    with torch.no_grad():
        td = env.rollout(steps, policy, break_when_any_done=False)
    return agents, td


def batch_of(agent: GroupAgent, td: TensorDictBase) -> TensorDictBase:
    return td.reshape(-1).select(*agent.loss.in_keys, strict=False)


def test_gamfq_draws_its_own_next_gates_by_default():
    agents, _ = rollout("gamfq")
    assert agents[G].loss.share_next_mean_action is False


def test_value_given_drops_what_only_the_mean_action_reads():
    agents, _ = rollout("gamfq")
    net = agents[G].value_network
    part = value_given(net, (G, "mean_action"), (G, "action_value"))
    names = [type(m).__name__ for m in part.module]
    assert names == ["ObservationEncoder", "QHead"]
    assert (G, "mean_action") in part.in_keys
    # a network without a mean-action module (IQL) has nothing to drop
    iql, _ = rollout("iql")
    assert value_given(iql[G].value_network, (G, "mean_action"), (G, "action_value")) is None


def count_calls(module: torch.nn.Module) -> list[int]:
    calls = [0]
    module.register_forward_hook(lambda *_: calls.__setitem__(0, calls[0] + 1))
    return calls


@pytest.mark.parametrize("share, passes", [(True, 2), (False, 3)])
def test_gamfq_attention_runs_once_less_per_loss_call(share, passes):
    agents, td = rollout("gamfq", share_next_mean_action=share)
    agent = agents[G]
    assert agent.loss.share_next_mean_action is share
    gat = count_calls(agent.value_network.module["gat"])
    head = agent.value_network.module["q_head"]
    seen: list[torch.Tensor] = []
    head.register_forward_hook(lambda m, a, out: seen.append(out.get((G, "action_value"))))
    torch.manual_seed(3)
    out = agent.loss(batch_of(agent, td))
    assert gat[0] == passes and len(seen) == 3  # online s, target s', online s'
    # at construction target == online: the two passes on s' agree exactly when they see the
    # same gate draw, and the gate is stochastic, so they differ without sharing
    assert torch.equal(seen[1], seen[2]) is share
    # the online pass on s still trains the attention (through the gate's own terms)
    sum(v for k, v in out.items() if k.startswith("loss")).backward()
    gat_grads = [
        p.grad for n, p in agent.loss.named_parameters() if "gat" in n and "target" not in n
    ]
    assert gat_grads and all(g is not None and g.abs().sum() > 0 for g in gat_grads)


def test_mfq_loss_is_the_same_either_way():
    """MFQ's mean action has no parameters: sharing the target's draw changes nothing."""
    agents, td = rollout("mfq")
    loss = agents[G].loss
    assert loss.share_next_mean_action  # MFQ has no option: always on
    mean_action = count_calls(agents[G].value_network.module["mean_action"])
    losses = []
    for share in (True, False):
        loss.share_next_mean_action = share
        torch.manual_seed(3)
        losses.append(loss(batch_of(agents[G], td))["loss"])
    assert mean_action[0] == 2 + 3  # shared: online s and target s'; then all three passes
    torch.testing.assert_close(losses[0], losses[1])
