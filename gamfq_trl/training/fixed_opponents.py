"""One group played by a fixed team during training (``train.fixed_opponents``): a diagnostic.

The default stays pure self-play (issue 10: the paper's method; the fixed teams are the
yardstick, not a teacher). This option answers a question self-play cannot: does a group fail
to learn a behaviour because its learner cannot find it, or because the partner it learns
against keeps moving? With ``train.fixed_opponents`` one group is played by a fixed team
(``random``, ``chaser`` or ``scripted``, :mod:`gamfq_trl.evaluation.opponents`) for the whole
run; that group neither learns nor fills a replay buffer, and the other learns against a
stationary opponent::

    python scripts/train.py env=predator_prey +train.fixed_opponents.predator=scripted \\
        train.shared_network=false

The fixed group's networks are built and saved untrained, so its in-training evaluations and
face-offs mean nothing; score the learning group only (``pp_compare.py`` reads both halves).
A resumed run rebuilds the fixed team, so the one-step memory of ``chaser`` / ``scripted``
(their unsticking move) restarts at the resume point.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import torch
from tensordict.nn import TensorDictModuleBase

from gamfq_trl.evaluation.opponents import OPPONENTS, ChaserPolicy, RandomPolicy, ScriptedPolicy

__all__ = ["check_fixed_opponents", "fixed_opponent_policies"]


def check_fixed_opponents(
    fixed: Mapping[str, str], groups: Sequence[str], shared_network: bool, pool: bool
) -> None:
    """Raise a one-line ``ValueError`` for a ``train.fixed_opponents`` that cannot work: an
    unknown group or team, every group fixed, a network shared by both groups (the fixed
    group's side would stop training the other's network), or an opponent pool (it swaps
    the learning group's partner for snapshots)."""
    if not fixed:
        return
    unknown = sorted(set(fixed) - set(groups))
    if unknown:
        raise ValueError(
            f"train.fixed_opponents names {unknown}, not groups of this task (groups "
            f"{list(groups)})"
        )
    for group, kind in fixed.items():
        if kind not in OPPONENTS:
            raise ValueError(
                f"train.fixed_opponents.{group}={kind!r} is not a fixed team; allowed: "
                f"{list(OPPONENTS)}"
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
    env: Any, fixed: Mapping[str, str], generator: torch.Generator | None = None
) -> dict[str, TensorDictModuleBase]:
    """Group -> the fixed team's acting module for ``env`` (a ``make_env`` env), as the
    face-offs build them (the task's sizes, speeds and action tables read from ``env``)."""
    policies: dict[str, TensorDictModuleBase] = {}
    for group, kind in fixed.items():
        if kind == "random":
            policies[group] = RandomPolicy(group, int(env.n_actions[group]), generator)
        elif kind == "chaser":
            policies[group] = ChaserPolicy.from_env(env, group, generator=generator)
        else:
            policies[group] = ScriptedPolicy.from_env(env, group, generator=generator)
    return policies
