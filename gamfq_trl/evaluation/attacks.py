"""Which attack cells an enemy covers, and attack diagnostics counted from it.

An agent anchored at ``pos`` attacks the cell ``pos + offset`` for each attack offset of
its :class:`~gamfq_trl.evaluation.actions.ActionTable`; an enemy of width ``we`` anchored
at ``e`` covers the cells ``e .. e + we - 1`` in both coordinates (2x2 predators). One
function, :func:`covered_attack_cells`, answers "is there a living enemy on attack cell k";
the scripted opponents act on it and the diagnostics below count with it:

* **attack accuracy**: attacks that hit an enemy / all attack actions of alive agents;
* **reach use**: among alive agents' steps with an enemy on one of their attack cells, the
  fraction on which the agent attacked an enemy (chose an attack whose cell is covered).

Attacks on food (battle-gathering) or empty cells count as misses. Groups without attacks
(prey) have no diagnostics.

>>> specs = attack_specs(env)                                    # doctest: +SKIP
>>> counts = attack_counts(td, specs["red"])                     # doctest: +SKIP
>>> attack_rates(counts.attacks.sum(), counts.hits.sum(), counts.reach.sum())  # doctest: +SKIP
{'attack_accuracy': 0.57, 'reach_use': 0.9}
"""

from __future__ import annotations

from typing import Any, NamedTuple

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey

from .actions import ActionTable, attack_offsets, move_offsets

__all__ = [
    "ATTACK_KEYS",
    "AttackCounts",
    "AttackSpec",
    "attack_counts",
    "attack_rates",
    "attack_specs",
    "attack_value_gap",
    "covered_attack_cells",
    "env_action_table",
]

ATTACK_KEYS = ("attack_accuracy", "reach_use")
"""Names of the two rates returned by :func:`attack_rates`."""


def covered_attack_cells(
    pos: torch.Tensor,
    attacks: torch.Tensor,
    epos: torch.Tensor,
    emask: torch.Tensor,
    enemy_width: int,
) -> torch.Tensor:
    """Whether a living enemy covers each attack cell: bool ``[..., n, na]``.

    ``pos`` int ``[..., n, 2]`` agent anchors, ``attacks`` int ``[na, 2]`` attack offsets,
    ``epos`` int ``[..., m, 2]`` enemy anchors, ``emask`` bool ``[..., m]`` living enemies.
    """
    cells = pos[..., :, None, :] + attacks  # [..., n, na, 2]
    cx, cy = cells[..., 0, None], cells[..., 1, None]  # [..., n, na, 1]
    ex, ey = epos[..., None, None, :, 0], epos[..., None, None, :, 1]  # [..., 1, 1, m]
    hi = enemy_width - 1
    inside = (cx >= ex) & (cx <= ex + hi) & (cy >= ey) & (cy <= ey + hi)  # [..., n, na, m]
    return (inside & emask[..., None, None, :]).any(-1)


def env_action_table(env: Any, group: str) -> tuple[ActionTable, str, int]:
    """The action table of ``group`` in a ``gamfq_trl.envs.make_env`` env, built from the
    task's speeds, attack ranges and agent sizes, with the enemy group and its width.

    Raises ``ValueError`` when the table's action count differs from the env's.
    """
    task = env.task
    sizes = task.agent_sizes()
    if task.name == "predator_prey":
        if group == "predator":
            speed, attack = task.predator_speed, task.predator_attack_range
        else:
            speed, attack = task.prey_speed, 0.0
    else:
        speed, attack = task.speed, task.attack_range
    width = int(sizes[group])
    table = ActionTable(move_offsets(speed), attack_offsets(attack, width), width)
    n_actions = int(env.n_actions[group])
    if table.n_actions != n_actions:
        raise ValueError(
            f"action table of {group!r} has {table.n_actions} actions, env has {n_actions}"
        )
    ga, gb = env.group_names[:2]
    enemy = gb if group == ga else ga
    return table, enemy, int(sizes[enemy])


class AttackSpec(NamedTuple):
    """What :func:`attack_counts` needs about one group: its group name, its attack
    offsets (int ``[na, 2]``), its first attack action, the enemy group and its width."""

    group: str
    attacks: torch.Tensor
    attack_base: int
    enemy: str
    enemy_width: int

    @classmethod
    def from_table(cls, group: str, table: ActionTable, enemy: str, enemy_width: int) -> AttackSpec:
        """Build from an :class:`ActionTable`."""
        attacks = torch.tensor(table.attacks, dtype=torch.int64).reshape(-1, 2)
        return cls(group, attacks, table.attack_base, enemy, int(enemy_width))


def attack_specs(env: Any) -> dict[str, AttackSpec]:
    """One :class:`AttackSpec` per group of ``env`` that has attack actions (not prey)."""
    base = env.base_env if hasattr(env, "base_env") else env
    out = {}
    for g in base.group_names[:2]:
        table, enemy, width = env_action_table(base, g)
        if table.attacks:
            out[g] = AttackSpec.from_table(g, table, enemy, width)
    return out


class AttackCounts(NamedTuple):
    """Per-world counts ``[...]`` (int64, summed over the group's agents): ``attacks``
    (attack actions of alive agents), ``hits`` (of those, on a cell an enemy covers) and
    ``reach`` (alive agents with an enemy on one of their attack cells). Reach use is
    ``hits / reach``: a hit implies the enemy was within reach."""

    attacks: torch.Tensor
    hits: torch.Tensor
    reach: torch.Tensor


def attack_counts(td: TensorDictBase, spec: AttackSpec) -> AttackCounts:
    """Count attacks, hits and in-reach agent-steps of ``spec.group`` in ``td``.

    Reads the root ``(g, "position")``, ``(g, "mask")``, ``(g, "action")`` of the group and
    the enemy's position and mask (the state the actions were chosen in); any leading batch
    shape ``[...]`` (e.g. ``[B]`` or a collector's ``[B, T]``), which the counts keep.
    """
    pos = td.get((spec.group, "position"))
    mask = td.get((spec.group, "mask")).bool()
    action = td.get((spec.group, "action")).long()
    epos = td.get((spec.enemy, "position"))
    emask = td.get((spec.enemy, "mask")).bool() & (epos >= 0).all(-1)
    covered = covered_attack_cells(pos, spec.attacks.to(pos.device), epos, emask, spec.enemy_width)
    k = action - spec.attack_base
    attacking = mask & (k >= 0) & (k < covered.shape[-1])
    hit = covered.gather(-1, k.clamp(0, covered.shape[-1] - 1)[..., None])[..., 0] & attacking
    reach = covered.any(-1) & mask
    return AttackCounts(attacking.sum(-1), hit.sum(-1), reach.sum(-1))


def attack_rates(attacks: float, hits: float, reach: float) -> dict[str, float]:
    """``attack_accuracy = hits / attacks`` and ``reach_use = hits / reach``; a rate whose
    denominator is zero is left out (no NaN)."""
    out = {}
    if attacks > 0:
        out["attack_accuracy"] = float(hits) / float(attacks)
    if reach > 0:
        out["reach_use"] = float(hits) / float(reach)
    return out


def attack_value_gap(
    td: TensorDictBase, spec: AttackSpec, key: NestedKey | None = None
) -> dict[str, float]:
    """Does a network rank the attacks that hit above those that miss?

    Over the alive agent-steps of ``spec.group`` with an enemy within attack reach, the mean
    of ``td[key]`` (default ``(group, "action_value")``; MFAC's actor writes ``"logits"``)
    over the attacks whose cell an enemy covers (``hit``), over the other attacks (``miss``)
    and over the moves (``move``); ``argmax_hits``: the share of those steps whose largest
    entry is a hitting attack; ``reach_steps``: how many steps. A Q network that learned to
    aim has ``hit`` well above ``miss``; empty dict when no step has an enemy in reach.
    """
    values = td.get(key or (spec.group, "action_value"))
    pos = td.get((spec.group, "position"))
    mask = td.get((spec.group, "mask")).bool()
    epos = td.get((spec.enemy, "position"))
    emask = td.get((spec.enemy, "mask")).bool() & (epos >= 0).all(-1)
    covered = covered_attack_cells(pos, spec.attacks.to(pos.device), epos, emask, spec.enemy_width)
    reach = covered.any(-1) & mask
    if not reach.any():
        return {}
    base, na = spec.attack_base, covered.shape[-1]
    v, cov = values[reach], covered[reach]  # [m, A], [m, na]
    attacks = v[:, base : base + na]
    best = v.argmax(-1) - base
    in_attacks = (best >= 0) & (best < na)
    best_hits = in_attacks & cov.gather(-1, best.clamp(0, na - 1)[:, None])[:, 0]
    out = {
        "reach_steps": float(reach.sum()),
        "hit": float(attacks[cov].mean()),
        "move": float(v[:, :base].mean()) if base > 0 else float("nan"),
        "argmax_hits": float(best_hits.float().mean()),
    }
    out["miss"] = float(attacks[~cov].mean()) if (~cov).any() else float("nan")
    return out
