"""n-step transitions for the replay buffer (``train.n_step``) and for the fresh batches of
on-policy agents (MFAC's ``algo.n_step``).

A kill pays its reward a few steps after the hits that made it; with one-step TD targets and
a slowly moving target network that credit reaches the first hit only after several target
refreshes. An n-step transition carries ``G = sum_{i<k} gamma^i r_{t+i}`` and the state
``s_{t+k}``, so the target is ``G + gamma^k (1 - terminated) v(s_{t+k})``.

torchrl's ``MultiStep`` post-processor reads one root reward and done flag per env; here the
rewards and terminations are per agent (an agent may die inside the window while its team
plays on) and the mean action at ``s_{t+k}`` needs every agent of the world at the same time
step, so the window is cut per world (at the episode's end and the batch's end) and per agent
only the reward sum and the terminal flag stop at its death.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase

__all__ = ["n_step_transitions"]


def n_step_transitions(
    batch: TensorDictBase, groups: list[str], n: int, gamma: float
) -> TensorDictBase:
    """Rewrite a collector batch ``[B, T]`` (time last) into n-step transitions.

    For every step ``t`` the window ends at ``e = min(t + n - 1, end of t's episode, T - 1)``
    (the same for all agents of a world). The returned batch has the root entries of ``t`` and
    the ``"next"`` entries of ``e``, except, per group ``g``: ``("next", g, "reward")`` =
    ``sum_{i<=e-t} gamma^i r_{t+i}``, ``("next", g, "terminated")`` = the agent died (or its
    world terminated) inside the window, and ``("next", g, "discount")`` = ``gamma^(e-t+1)``,
    which :class:`~gamfq_trl.objectives.MeanFieldDQNLoss` uses instead of ``gamma``.
    ``n = 1`` gives back the one-step transitions (plus the ``discount`` entry).
    """
    if n < 1:
        raise ValueError(f"train.n_step={n} must be >= 1")
    if batch.ndim != 2:
        raise ValueError(f"expected a [num_envs, time] batch, got batch size {batch.batch_size}")
    B, T = batch.shape
    device = batch.device
    ep_done = batch.get(("next", "done")).reshape(B, T)  # world's episode ends after step t
    t_idx = torch.arange(T, device=device)
    end = torch.full((B, T), T - 1, dtype=torch.long, device=device)
    # first episode end at or after t, capped at t + n - 1 and the batch end
    for i in range(n - 1, -1, -1):
        ti = (t_idx + i).clamp(max=T - 1)
        hit = ep_done[:, ti] & (t_idx + i < T)
        end = torch.where(hit, ti.expand(B, T), end)
    end = torch.minimum(end, (t_idx + n - 1).clamp(max=T - 1).expand(B, T))
    length = end - t_idx + 1  # [B, T], >= 1
    rows = torch.arange(B, device=device)[:, None].expand(B, T)
    nxt = batch.get("next")[rows, end]
    out = batch.copy()
    for g in groups:
        reward = batch.get(("next", g, "reward"))  # [B, T, n_g, 1]
        terminated = batch.get(("next", g, "terminated"))
        total = torch.zeros_like(reward)
        dead = torch.zeros_like(terminated)
        for i in range(n):
            ti = (t_idx + i).clamp(max=T - 1)
            inside = (i < length)[..., None, None]  # [B, T, 1, 1]
            live = inside & ~dead
            total = total + torch.where(live, gamma**i * reward[:, ti], 0.0)
            dead = dead | (inside & terminated[:, ti])
        sub = nxt.get(g).copy()
        sub.set("reward", total)
        sub.set("terminated", dead)
        disc = (gamma ** length.to(reward.dtype))[..., None, None].expand_as(reward)
        sub.set("discount", disc.contiguous())
        nxt.set(g, sub)
    out.set("next", nxt)
    return out
