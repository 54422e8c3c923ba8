"""One group played by a fixed team during training (``train.fixed_opponents``): a diagnostic.

The default stays pure self-play (issue 10: the paper's method; the fixed teams are the
yardstick, not a teacher). This option answers a question self-play cannot: does a group fail
to learn a behaviour because its learner cannot find it, or because the partner it learns
against keeps moving? With ``train.fixed_opponents`` one group is played by a fixed team
(``random``, ``chaser`` or ``scripted``, :mod:`gamfq_trl.evaluation.opponents`), or by that
group of a trained run (a run directory for its final networks, or a checkpoint file; same
task, any algorithm, played greedily with the weights its run plays with, as face-offs play
it), for the whole run; that
group neither learns nor fills a replay buffer, and the other learns against a stationary
opponent::

    python scripts/train.py env=predator_prey +train.fixed_opponents.predator=scripted
    python scripts/train.py env=predator_prey +train.fixed_opponents.predator=runs/pp/s0
    python scripts/train.py env=predator_prey '+train.fixed_opponents.predator=[chaser,runs/pp/s0]'

A list is a mixture (:class:`FixedMixture`): one of its members, drawn uniformly for every
collector batch, plays the group (does a partner mix transfer better than one partner?).

The fixed group's own networks are built and saved untrained, so its in-training evaluations
and face-offs mean nothing; score the learning group only (``pp_compare.py`` reads both
halves). A resumed run rebuilds the fixed team, so the one-step memory of ``chaser`` /
``scripted`` (their unsticking move) restarts at the resume point, and a mixture's draws
restart from the run's seed: such a resume is not exact.
"""

from __future__ import annotations

import random
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase, set_interaction_type
from torch import nn

from gamfq_trl.evaluation.opponents import OPPONENTS
from gamfq_trl.evaluation.runs import load_run

__all__ = [
    "FixedMixture",
    "GreedyPolicy",
    "check_fixed_opponents",
    "fixed_opponent_policies",
]


class GreedyPolicy(TensorDictModuleBase):
    """Plays ``policy`` greedily and without gradients (a trained group as a fixed team)."""

    def __init__(self, policy: TensorDictModuleBase) -> None:
        super().__init__()
        self.policy = policy
        for p in policy.parameters():
            p.requires_grad_(False)
        self.in_keys = list(policy.in_keys)
        self.out_keys = list(policy.out_keys)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Act with the wrapped policy under deterministic interaction (argmax actions)."""
        with set_interaction_type("deterministic"), torch.no_grad():
            return self.policy(tensordict)


class FixedMixture(TensorDictModuleBase):
    """Several fixed teams for one ``group``; :meth:`draw` picks the one that plays until the
    next draw (the training loop draws once per collector batch, with ``rng``).

    Only the group's action is written back, so every batch carries the same keys whoever
    plays (a trained member's Q values and gates stay out of the collected data)."""

    def __init__(self, group: str, members: Sequence[TensorDictModuleBase], rng: random.Random):
        super().__init__()
        if not members:
            raise ValueError(f"train.fixed_opponents.{group} is an empty list")
        self.group = group
        self.members = nn.ModuleList(members)
        self.rng = rng
        self.current = 0
        self.in_keys = sorted({k for m in members for k in m.in_keys}, key=str)
        self.out_keys = [(group, "action")]

    def draw(self) -> int:
        """Pick the member that plays next; returns its index."""
        self.current = self.rng.randrange(len(self.members))
        return self.current

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Act with the current member on a copy; write only the group's action."""
        member = self.members[self.current]
        played = member(tensordict.select(*member.in_keys, strict=False).copy())
        tensordict.set((self.group, "action"), played.get((self.group, "action")))
        return tensordict


def _entries(value: Any) -> list[str]:
    """A ``train.fixed_opponents`` value as a list of team names / run paths."""
    if isinstance(value, str):
        return [value]
    return [str(v) for v in value]


def check_fixed_opponents(
    fixed: Mapping[str, Any], groups: Sequence[str], shared_network: bool, pool: bool
) -> None:
    """Raise a one-line ``ValueError`` for a ``train.fixed_opponents`` that cannot work: an
    unknown group, team or path, an empty list, every group fixed, a network shared by both
    groups (the fixed group's side would stop training the other's network), or an opponent
    pool (it swaps the learning group's partner for snapshots). A path is only checked to
    exist here; :func:`fixed_opponent_policies` loads it (as face-offs do, one-line
    :class:`~gamfq_trl.evaluation.runs.RunError` if it is no run of this task)."""
    if not fixed:
        return
    unknown = sorted(set(fixed) - set(groups))
    if unknown:
        raise ValueError(
            f"train.fixed_opponents names {unknown}, not groups of this task (groups "
            f"{list(groups)})"
        )
    for group, value in fixed.items():
        entries = _entries(value)
        if not entries:
            raise ValueError(f"train.fixed_opponents.{group} is an empty list")
        for kind in entries:
            if kind not in OPPONENTS and not Path(kind).exists():
                raise ValueError(
                    f"train.fixed_opponents.{group}={kind!r} is neither a fixed team "
                    f"({', '.join(OPPONENTS)}) nor a run directory or checkpoint file"
                )
    if set(fixed) == set(groups):
        raise ValueError(
            f"train.fixed_opponents={dict(fixed)} fixes every group: nothing would learn"
        )
    if shared_network:
        raise ValueError(
            "train.fixed_opponents with a network shared by both groups (train.shared_network, "
            "on by default for battle tasks): use train.shared_network=false"
        )
    if pool:
        raise ValueError(
            "train.fixed_opponents with an opponent pool (train.opponent_pool / "
            "train.pool_from): use one or the other"
        )


def fixed_opponent_policies(
    env: Any, fixed: Mapping[str, Any], seed: int = 0
) -> dict[str, TensorDictModuleBase]:
    """Group -> the acting module of its fixed team for ``env`` (a ``make_env`` env), built as
    face-offs build their sides (:func:`~gamfq_trl.evaluation.runs.load_run` and
    :meth:`~gamfq_trl.evaluation.runs.LoadedRun.group_policy`): a fixed team reads the
    task's sizes and action tables from ``env``; a trained run (of this task, any
    algorithm) plays its final networks with its ``train.eval_weights``, wrapped in
    :class:`GreedyPolicy`; a list of them is a :class:`FixedMixture` drawing with
    ``random.Random(seed)``. Loading runs outside torch's global random stream, so the
    learning group's draws do not depend on what its partner is.

    Raises a one-line ``ValueError`` for a run of another task or a recurrent one (its
    carried state is not primed)."""
    policies: dict[str, TensorDictModuleBase] = {}
    for group, value in fixed.items():
        members = [_fixed_policy(env, group, kind) for kind in _entries(value)]
        if isinstance(value, str):
            policies[group] = members[0]
        else:
            policies[group] = FixedMixture(group, members, random.Random(seed))
    return policies


def _fixed_policy(env: Any, group: str, kind: str) -> TensorDictModuleBase:
    """One fixed team (a name of :data:`OPPONENTS` or a run path) for ``group``."""
    with torch.random.fork_rng():  # rebuilding a run's networks draws initial weights
        run = load_run(kind, task=env.task.name)
        policy, primers = run.group_policy(env, group)
    if run.is_fixed:
        return policy
    if primers:
        raise ValueError(
            f"train.fixed_opponents.{group}={kind!r}: a recurrent policy cannot be a fixed "
            "opponent (its carried state is not primed)"
        )
    return GreedyPolicy(policy)
