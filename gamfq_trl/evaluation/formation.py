"""How spread out a team plays: the mean distance of its living agents to their centroid.

A diagnostic for the battle tasks (docs/learning.md "Why the Battle-Gathering teams lose to
`scripted`"): the fixed teams advance as one block, and a trained team that scatters (on
Battle-Gathering, over the food) is taken a few agents at a time. :func:`spread_trace` plays
greedy steps between two sides from the same starts and reports each team's spread at
chosen steps.

>>> from gamfq_trl.evaluation import load_run                      # doctest: +SKIP
>>> spread_trace(load_run("scripted"), load_run("scripted"), task="battle")  # doctest: +SKIP
{'steps': [0, 10, 25, 40, 60], 'red': {'spread': [...], 'alive': [...]}, 'blue': {...}}
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import torch
from tensordict.nn import set_interaction_type
from torchrl.envs.utils import step_mdp

from .faceoff import eval_env_options, pair_policy
from .runs import LoadedRun, check_same_task

__all__ = ["spread_trace", "team_spread"]


def team_spread(position: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Per world, the mean distance (in cells) of a team's living agents to their centroid.

    ``position`` ``[B, n, 2]``, ``mask`` bool ``[B, n]`` (living agents); ``[B]`` float,
    NaN for a world with fewer than two living agents.
    """
    pos = position.to(torch.float64)
    alive = mask.to(torch.float64).unsqueeze(-1)  # [B, n, 1]
    count = alive.sum(-2)  # [B, 1]
    centre = (pos * alive).sum(-2) / count.clamp_min(1.0)  # [B, 2]
    dist = (pos - centre.unsqueeze(-2)).norm(dim=-1)  # [B, n]
    mean = (dist * alive.squeeze(-1)).sum(-1) / count.squeeze(-1).clamp_min(1.0)
    return torch.where(count.squeeze(-1) >= 2, mean, torch.full_like(mean, math.nan))


def spread_trace(
    side_a: LoadedRun,
    side_b: LoadedRun,
    *,
    task: str | None = None,
    steps: Sequence[int] = (0, 10, 25, 40, 60),
    worlds: int = 8,
    seed: int = 0,
) -> dict[str, Any]:
    """Play ``max(steps)`` greedy steps of ``side_a`` (group A: red / predator) against
    ``side_b`` on ``worlds`` worlds and return, per group, the team's :func:`team_spread`
    and its living agents at each of ``steps`` (means over the worlds where the team has two
    or more agents, so a wiped-out team reads NaN). Worlds that finish are not reset: a
    world's state after its last step stays as it was.
    """
    from gamfq_trl.envs import make_env

    steps = sorted({int(s) for s in steps})
    if not steps or steps[0] < 0 or worlds < 1:
        raise ValueError(f"steps {list(steps)} must be >= 0 and worlds={worlds} >= 1")
    task = check_same_task(side_a, side_b, task=task)
    opts = {**eval_env_options([side_a, side_b], task), "num_envs": int(worlds), "seed": seed}
    opts["max_steps"] = max(int(opts.get("max_steps", 0) or 0), steps[-1] + 1)
    base = make_env(task, **opts)
    ga, gb = base.group_names[:2]
    env, policy, hooks = pair_policy(base, side_a, side_b, torch.Generator().manual_seed(seed))
    for hook in hooks:
        hook()
    out: dict[str, Any] = {"task": task, "steps": steps, "worlds": int(worlds)}
    out.update({g: {"spread": [], "alive": []} for g in (ga, gb)})
    with set_interaction_type("deterministic"), torch.no_grad():
        td = env.reset()
        for t in range(steps[-1] + 1):
            if t in steps:
                for g in (ga, gb):
                    mask = td.get((g, "mask")).bool()
                    spread = team_spread(td.get((g, "position")), mask)
                    kept = spread[~spread.isnan()]
                    out[g]["spread"].append(float(kept.mean()) if len(kept) else math.nan)
                    out[g]["alive"].append(float(mask.sum(-1).double().mean()))
            if t == steps[-1]:
                break
            td = step_mdp(env.step(policy(td)))
    return out
