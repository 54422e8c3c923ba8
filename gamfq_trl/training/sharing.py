"""One network for both self-play teams (``train.shared_network=true``).

The two groups of the battle tasks are symmetric (same agent type, observation and actions),
so one network can act for both and learn from both teams' transitions: twice the data per
network at the same update cost. The network is built for the first group; the second group
plays it through :class:`GroupSwap`, which shows the policy the world from the second group's
side by swapping the two groups' entries, and its transitions enter the same replay buffer
through :func:`swap_groups`.

Why not torchrl's multi-agent parameter sharing (``MultiAgentMLP(share_params=True)``): that
shares weights across the agents *of one group*, which our per-group modules already do; here
the weights are shared across *groups*, whose keys differ.
"""

from __future__ import annotations

from typing import Any

from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from gamfq_trl.algorithms import GroupAgent

__all__ = ["SYMMETRIC_TASKS", "GroupSwap", "share_network", "swap_groups"]

SYMMETRIC_TASKS = ("battle", "battle_gathering")
"""Tasks whose two groups are the same agent type (one network can play both)."""


def swap_groups(td: TensorDictBase, a: str, b: str) -> TensorDictBase:
    """A shallow copy of ``td`` with the entries of groups ``a`` and ``b`` swapped, at the
    root and under ``"next"`` (no tensor is copied)."""
    out = td.copy()
    for prefix in ((), ("next",)):
        if prefix and "next" not in td.keys():  # noqa: SIM118 (TensorDict)
            continue
        src = td.get(prefix) if prefix else td
        dst = out.get(prefix) if prefix else out
        if prefix:
            dst = dst.copy()
            out.set(prefix, dst)
        ta, tb = src.get(a, None), src.get(b, None)
        if ta is not None:
            dst.set(b, ta)
        if tb is not None:
            dst.set(a, tb)
    return out


class GroupSwap(TensorDictModuleBase):
    """Run ``policy`` (built for group ``owner``) for group ``player``.

    The policy sees a view where ``owner``'s entries are ``player``'s and vice versa; what it
    writes for ``owner`` (action, Q values, the next LSTM state ...) is written back under
    ``player``. The sub-tensordicts are shared, not copied.
    """

    def __init__(self, policy: TensorDictModuleBase, owner: str, player: str) -> None:
        super().__init__()
        self.policy = policy
        self.owner, self.player = owner, player
        self.in_keys = [_rename(k, owner, player) for k in policy.in_keys]
        self.out_keys = [_rename(k, owner, player) for k in policy.out_keys]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Act for ``player`` with the owner's policy."""
        view = swap_groups(tensordict, self.owner, self.player)
        out = self.policy(view)
        swapped_back = swap_groups(out, self.owner, self.player)
        for key in self.out_keys:
            value = swapped_back.get(key, None)
            if value is not None:
                tensordict.set(key, value)
        return tensordict


def _rename(key: Any, a: str, b: str) -> Any:
    if isinstance(key, str):
        return b if key == a else a if key == b else key
    return tuple(b if k == a else a if k == b else k for k in key)


def share_network(agents: dict[str, GroupAgent], env: Any) -> dict[str, GroupAgent]:
    """Make every group after the first play and learn with the first group's agent.

    The other groups keep only their own primers (their carried state lives under their own
    keys); ``shared_with`` names the owner, whose loss, optimizer and target network they use.
    Raises a one-line ``ValueError`` when the groups are not symmetric.
    """
    groups = list(agents)
    owner = groups[0]
    if len(groups) != 2:
        raise ValueError(f"train.shared_network=true needs two groups, got {groups}")
    other = groups[1]
    task = getattr(getattr(env, "task", None), "name", None)
    if task not in SYMMETRIC_TASKS:
        raise ValueError(
            f"train.shared_network=true needs symmetric groups; task {task!r} has different "
            f"agent types (allowed: {', '.join(SYMMETRIC_TASKS)})"
        )
    for attr in ("obs_dim", "n_actions", "n_agents"):
        mine, theirs = getattr(env, attr)[owner], getattr(env, attr)[other]
        if mine != theirs:
            raise ValueError(
                f"train.shared_network=true needs symmetric groups; {attr} of {owner!r} is "
                f"{mine}, of {other!r} {theirs} (use it on battle tasks, not predator_prey)"
            )
    lead = agents[owner]
    agents[other] = GroupAgent(
        group=other,
        policy=GroupSwap(lead.policy, owner, other),
        value_network=lead.value_network,
        selector=lead.selector,
        loss=lead.loss,
        primers=agents[other].primers,
        optimizer=lead.optimizer,
        target_updater=lead.target_updater,
        grad_clip=lead.grad_clip,
        stats_keys={k: _rename(v, owner, other) for k, v in lead.stats_keys.items()},
        on_policy=lead.on_policy,
        shared_with=owner,
    )
    return agents
