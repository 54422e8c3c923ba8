"""Distance shaping of the learning rewards (``train.flee_shaping``, ``train.chase_shaping``).

Predator-Prey's prey are paid once, when they die (-1 for the hit, -0.5 for dying: one hit
kills them). With gamma 0.95 the values of a prey's moves then differ by a few percent of one
discounted death, and a trained prey flees little better than a random one: against the
``scripted`` predators, over the first 10 steps, 12% of the 800-episode run's prey moves
bring it closer to the nearest predator and 29% are the farthest move (a random prey: 19%
and 12%; the ``scripted`` prey: 0% and 100%; ``scripts/prey_moves.py``, docs/learning.md
"The prey do not flee").

Potential-based shaping (Ng, Harada & Russell 1999) adds ``F = gamma * Phi(s') - Phi(s)`` to
each reward; it leaves the optimal policies of an MDP unchanged (and the Nash equilibria of a
stochastic game, Devlin & Kudenko 2011) while paying for progress at every step. Here

* a fleeing agent (prey): ``Phi = coef * scale * min(d, cap) / cap``;
* an attacking agent (predators, battle teams): ``Phi = -coef * scale * min(d, cap) / cap``,

with ``d`` the Euclidean gap between the agent's body and the nearest living enemy body,
``cap`` the group's neighbour radius R, ``scale`` the group's largest event reward
(:meth:`TaskConfig.group_reward_scale`, so ``coef`` is a fraction of the reward the loss
divides by). An agent that is dead at ``s'`` takes its role's worst potential (a caught
prey is at distance 0, a dead attacker as far as ``cap``) and one with no living enemy its
best (an attacker whose enemies are all dead has nothing left to approach), so dying never
pays and the last kill is not penalised. Only the learning signal changes: the episode logs
keep the env's own rewards.

Potential-based shaping also leaves the gaps between a state's optimal action values as they
were (``Q*_shaped(s, a) = Q*(s, a) - Phi(s)``): it speeds learning up, but once the values are
learned one move leads another by no more than before. The **distance reward**
(``train.flee_reward``, ``train.chase_reward``) does widen them: it adds ``scale * Phi(s')``
(the ``Phi`` above, without the ``-Phi(s)`` that cancels) to the reward of every agent that
acts, so a prey is paid at once for where its move takes it (``coef * scale`` at distance
``cap`` or more, 0 once caught) and an attacker pays for every step spent away from its
enemies. It changes the task (a prey is paid for distance, not only for living), so it is a
separate option.
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDictBase

from gamfq_trl.evaluation.opponents import block_gap

__all__ = ["distance_shaping", "shaping_roles"]


def shaping_roles(task: Any, flee: float, chase: float, kind: str = "shaping") -> dict[str, float]:
    """Signed coefficient per group of ``task`` (a :class:`TaskConfig`): ``+flee`` for
    predator-prey's prey, ``-chase`` for every attacking group; groups at 0 are left out.
    ``kind`` names the options in errors (``shaping``: ``train.flee_shaping`` /
    ``train.chase_shaping``; ``reward``: ``train.flee_reward`` / ``train.chase_reward``).
    Raises ``ValueError`` for a negative coefficient or ``flee`` on a task without prey."""
    for name, value in ((f"flee_{kind}", flee), (f"chase_{kind}", chase)):
        if not value >= 0.0:
            raise ValueError(f"train.{name}={value} must be >= 0 (0: the env's rewards)")
    groups = list(task.groups)
    if flee and "prey" not in groups:
        raise ValueError(
            f"train.flee_{kind}={flee} shapes prey, and task {task.name!r} has none "
            f"(groups {groups}); it applies to predator_prey"
        )
    coefs = {g: (flee if g == "prey" else -chase) for g in groups}
    return {g: c for g, c in coefs.items() if c}


def _potential(
    root: TensorDictBase, group: str, enemy: str, sizes: dict[str, int], cap: float, sign: float
) -> torch.Tensor:
    """``sign * min(d, cap) / cap`` ``[*B, n]`` from each agent of ``group`` to the nearest
    living ``enemy`` on the positions of ``root`` (``sign`` +1: flee, -1: chase), with the
    role's worst value where the agent is dead and its best where no enemy lives."""
    pos, alive = root.get((group, "position")), root.get((group, "mask")).bool()
    enemy_pos, enemy_alive = root.get((enemy, "position")), root.get((enemy, "mask")).bool()
    gap = block_gap(
        pos[..., :, None, :], int(sizes[group]), enemy_pos[..., None, :, :], int(sizes[enemy])
    )
    gap = gap.masked_fill(~enemy_alive[..., None, :], float("inf")).amin(-1)
    frac = gap.clamp(max=cap) / cap
    frac = frac.masked_fill(~enemy_alive.any(-1, keepdim=True), (1.0 + sign) / 2)
    frac = frac.masked_fill(~alive, (1.0 - sign) / 2)
    return sign * frac


def distance_shaping(
    batch: TensorDictBase,
    task: Any,
    coefs: dict[str, float],
    gamma: float | dict[str, float],
    dense: dict[str, float] | None = None,
) -> TensorDictBase:
    """A shallow copy of ``batch`` whose ``("next", g, "reward")`` ``[*B, n, 1]`` has the
    potential-based term ``gamma * Phi(s') - Phi(s)`` added for every group in ``coefs``
    and the distance reward ``Phi(s')`` for every group in ``dense`` (both from
    :func:`shaping_roles`, each ``Phi`` with its own coefficient; see the module docstring).
    Both are 0 for agents that were dead when acting. ``gamma``: one discount, or one per
    group (``algo.group_gamma``). With nothing to add, returns ``batch`` itself."""
    dense = dense or {}
    if not coefs and not dense:
        return batch
    groups = list(task.groups)
    if len(groups) != 2:
        raise ValueError(f"distance shaping needs two groups, task {task.name!r} has {groups}")
    sizes = task.agent_sizes()
    out = batch.copy()
    nxt = out.get("next").copy()
    out.set("next", nxt)
    for g in [g for g in groups if g in coefs or g in dense]:
        enemy = groups[1] if g == groups[0] else groups[0]
        cap = float(task.group_radius(g))
        scale = float(task.group_reward_scale(g))

        acting = batch.get((g, "mask")).bool()
        term = torch.zeros(acting.shape, device=acting.device)
        if g in coefs:
            sign = 1.0 if coefs[g] > 0 else -1.0
            before = _potential(batch, g, enemy, sizes, cap, sign)
            after = _potential(batch.get("next"), g, enemy, sizes, cap, sign)
            g_gamma = gamma[g] if isinstance(gamma, dict) else gamma
            term = term + abs(coefs[g]) * scale * (g_gamma * after - before)
        if g in dense:
            sign = 1.0 if dense[g] > 0 else -1.0
            after = _potential(batch.get("next"), g, enemy, sizes, cap, sign)
            term = term + abs(dense[g]) * scale * after
        term = term.masked_fill(~acting, 0.0).unsqueeze(-1)
        reward = batch.get(("next", g, "reward"))
        sub = nxt.get(g).copy()
        sub.set("reward", reward + term.to(device=reward.device, dtype=reward.dtype))
        nxt.set(g, sub)
    return out
