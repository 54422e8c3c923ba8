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

import torch
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase, TensorDictSequential

from gamfq_trl.algorithms import GroupAgent

__all__ = [
    "SYMMETRIC_TASKS",
    "GroupSwap",
    "JointActing",
    "acting_policy",
    "share_network",
    "swap_groups",
]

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


class JointActing(TensorDictModuleBase):
    """Acting for both groups of a shared network in one forward pass.

    ``acting`` holds one switchable policy per group (``owner`` first; see
    :class:`~gamfq_trl.training.opponent_pool.SwitchablePolicy`); the other group's plays the
    owner's network through :class:`GroupSwap`. While neither plays a pool snapshot, the two
    groups' inputs are concatenated along the world dimension and the owner's live policy runs
    once on ``2 B`` worlds, instead of once per group on ``B``: the policy's cost on this
    CPU is mostly per-op overhead at 25 agents, so one pass over 50 costs little more than one
    over 25 (``scripts/bench_train.py``). Otherwise it calls each group's policy in turn.

    This is exact in distribution; bit for bit only where the policy's random draws come in
    the same order as with two calls (MFQ's exploration; GAMFQ draws both groups' gate
    noise before their action noise). It needs a policy that reads and writes only its own group's
    entries (and ``("next", group, ...)`` ones), which every algorithm here does.
    """

    def __init__(self, acting: dict[str, Any], owner: str, other: str) -> None:
        super().__init__()
        self.owner, self.other = owner, other
        self.groups = list(acting)
        self.acting = torch.nn.ModuleDict(acting)
        live = acting[owner].live
        for key in [*live.in_keys, *live.out_keys]:
            if _group_of(key) != owner:
                raise ValueError(
                    f"JointActing needs a policy that reads and writes only {owner!r} entries; "
                    f"it has {key!r}"
                )
        # the group-local entries the live policy reads, at the root and under "next"
        self._reads = {
            prefix: {k[len(prefix) + 1 :] for k in live.in_keys if _prefix(k) == prefix}
            for prefix in ((), ("next",))
        }
        self.in_keys = [k for p in acting.values() for k in p.in_keys]
        self.out_keys = [k for p in acting.values() for k in p.out_keys]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Act for every group (one joint pass unless a group plays a snapshot)."""
        if any(p.use_snapshot for p in self.acting.values()):
            for g in self.groups:
                tensordict = self.acting[g](tensordict)
            return tensordict
        live = self.acting[self.owner].live
        owner, other = self.owner, self.other
        worlds = tensordict.batch_size[0]
        joint = TensorDict({}, batch_size=[2 * worlds], device=tensordict.device)
        for prefix, reads in self._reads.items():
            if not reads:
                continue
            mine = tensordict.get((*prefix, owner)).select(*reads, strict=False)
            theirs = tensordict.get((*prefix, other)).select(*reads, strict=False)
            joint.set((*prefix, owner), torch.cat([mine, theirs], 0))
        out = live(joint)
        for key in live.out_keys:
            value = out.get(key, None)
            if value is None:
                continue
            prefix, leaf = _prefix(key), key[len(_prefix(key)) + 1 :]
            tensordict.set((*prefix, owner, *leaf), value[:worlds])
            tensordict.set((*prefix, other, *leaf), value[worlds:])
        return tensordict


def _prefix(key: Any) -> tuple:
    """``("next",)`` for a ``("next", group, ...)`` key, else ``()``."""
    return ("next",) if isinstance(key, tuple) and key[0] == "next" else ()


def _group_of(key: Any) -> Any:
    key = (key,) if isinstance(key, str) else key
    key = key[1:] if key[0] == "next" else key
    return key[0] if len(key) > 1 else None


def acting_policy(
    acting: dict[str, Any], agents: dict[str, GroupAgent], joint: bool = True
) -> TensorDictModuleBase:
    """The collector's policy over the groups' switchable policies ``acting``: with ``joint``
    (``train.joint_acting``), a :class:`JointActing` when the second group plays the first's
    network (``train.shared_network``); else the policies in sequence."""
    groups = list(acting)
    if joint and len(groups) == 2 and agents[groups[1]].shared_with == groups[0]:
        return JointActing(acting, groups[0], groups[1])
    return TensorDictSequential(*acting.values())
