"""Team reward mixing for the replay transitions (``train.team_reward``).

MAgent's rewards are individual: an agent is paid for its own hits and kills. In self-play a
team then has no reason to bring its stragglers into a fight that its front line is winning,
while the fixed opponents (``chaser``, ``scripted``) always advance as one block. Mixing a
fraction ``beta`` of the team's mean reward into every agent's reward (OpenAI Five's "team
spirit") pays each agent for its teammates' kills too:

    r'_i = (1 - beta) r_i + beta * mean_{j alive} r_j

with the mean over the agents of the same group that were alive when acting (``(g, "mask")``),
in the same world and step. ``beta = 0`` leaves the paper's individual rewards. Only the
learning signal changes: the episode logs keep the env's own rewards.
"""

from __future__ import annotations

from tensordict import TensorDictBase

__all__ = ["mix_team_reward"]


def mix_team_reward(batch: TensorDictBase, groups: list[str], beta: float) -> TensorDictBase:
    """A shallow copy of ``batch`` whose ``("next", g, "reward")`` ``[*B, n, 1]`` is mixed
    with the group's mean reward over its alive agents (see the module docstring).

    ``beta`` must lie in ``[0, 1]``; with 0 the batch is returned unchanged."""
    if not 0.0 <= beta <= 1.0:
        raise ValueError(f"train.team_reward={beta} must be in [0, 1] (0: individual rewards)")
    if beta == 0.0:
        return batch
    out = batch.copy()
    nxt = out.get("next").copy()
    out.set("next", nxt)
    for g in groups:
        reward = batch.get(("next", g, "reward"))
        alive = batch.get((g, "mask")).unsqueeze(-1).to(reward.dtype)
        team = (reward * alive).sum(-2, keepdim=True) / alive.sum(-2, keepdim=True).clamp_min(1)
        sub = nxt.get(g).copy()
        sub.set("reward", (1.0 - beta) * reward + beta * team)
        nxt.set(g, sub)
    return out
