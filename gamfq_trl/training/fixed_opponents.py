"""One group played by a fixed team during training (``train.fixed_opponents``): a diagnostic.

The default stays pure self-play (issue 10: the paper's method; the fixed teams are the
yardstick, not a teacher). This option answers a question self-play cannot: does a group fail
to learn a behaviour because its learner cannot find it, or because the partner it learns
against keeps moving? With ``train.fixed_opponents`` one group is played by a fixed team
(``random``, ``chaser`` or ``scripted``, :mod:`gamfq_trl.evaluation.opponents`), or by that
group of a trained run (a checkpoint file, or a run directory for its ``final.pt``; same task
and algorithm, played greedily with the weights its run plays with), for the whole run; that
group neither learns nor fills a replay buffer, and the other learns against a stationary
opponent::

    python scripts/train.py env=predator_prey +train.fixed_opponents.predator=scripted
    python scripts/train.py env=predator_prey +train.fixed_opponents.predator=runs/pp/s0

The fixed group's own networks are built and saved untrained, so its in-training evaluations
and face-offs mean nothing; score the learning group only (``pp_compare.py`` reads both
halves). A resumed run rebuilds the fixed team, so the one-step memory of ``chaser`` /
``scripted`` (their unsticking move) restarts at the resume point.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase, set_interaction_type

from gamfq_trl.algorithms import GroupAgent
from gamfq_trl.evaluation.opponents import OPPONENTS, ChaserPolicy, RandomPolicy, ScriptedPolicy
from gamfq_trl.training.checkpoint import CHECKPOINT_DIR
from gamfq_trl.training.pool_from import pool_members

__all__ = ["GreedyPolicy", "check_fixed_opponents", "fixed_checkpoint", "fixed_opponent_policies"]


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


def fixed_checkpoint(entry: str) -> Path | None:
    """The checkpoint file behind a ``train.fixed_opponents`` value that is not a fixed
    team's name: the file itself, or a run directory's ``checkpoints/final.pt``; ``None``
    when neither exists."""
    path = Path(entry)
    if path.is_file():
        return path
    final = path / CHECKPOINT_DIR / "final.pt"
    return final if final.is_file() else None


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
        if kind not in OPPONENTS and fixed_checkpoint(kind) is None:
            raise ValueError(
                f"train.fixed_opponents.{group}={kind!r} is neither a fixed team "
                f"({', '.join(OPPONENTS)}) nor a checkpoint file or run directory with "
                f"{CHECKPOINT_DIR}/final.pt"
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
    env: Any,
    fixed: Mapping[str, str],
    build_agents: Callable[[], dict[str, GroupAgent]] | None = None,
    algo: str | None = None,
    generator: torch.Generator | None = None,
) -> dict[str, TensorDictModuleBase]:
    """Group -> the fixed team's acting module for ``env`` (a ``make_env`` env): a fixed team
    as the face-offs build it (the task's sizes, speeds and action tables read from
    ``env``), or a trained run's group loaded into agents made by ``build_agents`` (this
    run's algorithm ``algo``) and wrapped in :class:`GreedyPolicy`.

    Raises a one-line ``ValueError`` for a checkpoint of another task or algorithm, one
    whose networks do not fit, or a recurrent one (its carried state is not primed)."""
    policies: dict[str, TensorDictModuleBase] = {}
    for group, kind in fixed.items():
        if kind not in OPPONENTS:
            if build_agents is None or algo is None:
                raise ValueError(f"train.fixed_opponents.{group}={kind!r} needs build_agents")
            path = fixed_checkpoint(kind)
            state = pool_members([path], build_agents, env.task.name, algo)[group][0]
            agents = build_agents()
            if agents[group].primers:
                raise ValueError(
                    f"train.fixed_opponents.{group}={kind!r}: a recurrent policy cannot be a "
                    "fixed opponent (its carried state is not primed)"
                )
            agents[group].policy.load_state_dict(state)
            policies[group] = GreedyPolicy(agents[group].policy)
        elif kind == "random":
            policies[group] = RandomPolicy(group, int(env.n_actions[group]), generator)
        elif kind == "chaser":
            policies[group] = ChaserPolicy.from_env(env, group, generator=generator)
        else:
            policies[group] = ScriptedPolicy.from_env(env, group, generator=generator)
    return policies
