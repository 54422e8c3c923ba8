"""Per-step state update and observation features of the batched env.

The hot path of :class:`~gamfq_trl.envs.batched.MAgentBatchedEnv` is compiled with numba:
vectorised numpy spent ~60 array operations per step on arrays of a few thousand elements,
so it paid numpy's per-call overhead ~60 times and cost 3-4x the MAgent2 engine step itself
(``scripts/bench_env.py``). The kernels below do the same work in one pass per group.

:func:`reference_features` is the same computation in plain vectorised numpy. It is the
readable specification of the observation layout (``docs/data_layout.md``) and
``tests/test_envs.py`` checks that the compiled :func:`fill_group` agrees with it on random
states with deaths, food and both neighbourhood modes.

Conventions (both implementations): for agent ``i`` of world ``b`` the observation slots
hold the ``K`` closest *alive* entities (agents of any group, or food) other than ``i`` with
Manhattan distance ``< R``, sorted by (distance, rank of the entity's column for ``i``'s
group; :func:`slot_ranks`); the mean-action neighbours are the ``K`` closest alive agents
among columns ``[nb_lo, nb_hi)`` (the own group for ``neighborhood="team"``, every agent for
``"all"``) under the same rule. Unused slots are
zeros; unused ``neighbor_index`` slots hold the agent's own index. Dead agents get all-zero
observations and no neighbours.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = [
    "SLOT_ORDERS",
    "absorb_group",
    "advance",
    "fill_group",
    "reference_features",
    "slot_ranks",
]

#: observation columns of one neighbour slot: present, teammate, enemy, food, hp, dx, dy
SLOT_WIDTH = 7

#: how entities at the same distance are ordered in the observation slots (``slot_ranks``)
SLOT_ORDERS = ("column", "ego")


def slot_ranks(sizes: list[int], n_food: int, order: str) -> tuple[np.ndarray, np.ndarray]:
    """Tie-break ranks of the entity columns, one row per agent group.

    Observation slots and neighbour lists sort entities by ``(distance, rank)``. With
    ``"column"`` the rank is the entity's column (agents of all groups in group order, then
    food) for every observer, so at equal distance the first group's agents come first: a
    red agent sees its teammates before its enemies, a blue agent its enemies before its
    teammates. When the ``K`` slots cannot hold everyone within ``R``, the two teams of one
    shared network then read differently built inputs from mirror-image states. ``"ego"``
    ranks from each observer's side: the other agent groups first (cyclically from the own
    group: ``g + 1, ..., g - 1``), then the own group, then food, each in column order, so
    both teams see what blue sees under ``"column"``.

    Args:
        sizes: agents per group, in group order.
        n_food: food columns after the agents (0: none).
        order: one of :data:`SLOT_ORDERS`.

    Returns:
        ``rank, unrank``: int64 ``[G, M]``; ``rank[g, col]`` is the tie-break rank of column
        ``col`` for observers of group ``g``, and ``unrank[g]`` its inverse permutation.

    Example:
        >>> rank, unrank = slot_ranks([2, 1], 1, "ego")
        >>> unrank.tolist()  # red sees blue, red, food; blue sees red, blue, food
        [[2, 0, 1, 3], [0, 1, 2, 3]]
    """
    if order not in SLOT_ORDERS:
        raise ValueError(f"slot_order={order!r} is not allowed; use one of {list(SLOT_ORDERS)}")
    G = len(sizes)
    starts = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    M = int(starts[-1]) + n_food
    food = np.arange(int(starts[-1]), M, dtype=np.int64)
    unrank = np.empty((G, M), np.int64)
    for g in range(G):
        seq = [(g + s) % G for s in range(1, G)] + [g] if order == "ego" else list(range(G))
        cols = [np.arange(starts[h], starts[h + 1], dtype=np.int64) for h in seq]
        unrank[g] = np.concatenate([*cols, food])
    rank = np.empty_like(unrank)
    rank[np.arange(G)[:, None], unrank] = np.arange(M, dtype=np.int64)[None, :]
    return rank, unrank


@njit(cache=True, nogil=True)
def absorb_group(
    b: int,
    cols: np.ndarray,
    n: int,
    eng_rew: np.ndarray,
    eng_pos: np.ndarray,
    eng_alive: np.ndarray,
    eng_hp: np.ndarray,
    is_agent: bool,
    rew: np.ndarray,
    pos: np.ndarray,
    alive: np.ndarray,
    hp: np.ndarray,
) -> int:
    """Copy the engine's buffers of one engine group of world ``b`` into the env state.

    ``cols[:n]`` are the fixed slots (state columns) of the engine's agents, in engine order;
    rewards and positions are read only when ``is_agent`` (food never moves). Compacts the
    slots of the survivors to the front of ``cols`` (the engine's ``clear_dead`` keeps them
    in order) and returns their number.
    """
    k = 0
    for e in range(n):
        c = cols[e]
        if is_agent:
            rew[b, c] = eng_rew[e]
            pos[b, c, 0] = eng_pos[e, 0]
            pos[b, c, 1] = eng_pos[e, 1]
        a = eng_alive[e]
        hp[b, c] = eng_hp[e]
        alive[b, c] = a
        if a:
            cols[k] = c
            k += 1
    return k


@njit(cache=True, nogil=True)
def advance(
    act: np.ndarray,
    rew: np.ndarray,
    alive: np.ndarray,
    pos: np.ndarray,
    hp: np.ndarray,
    prev: np.ndarray,
    last_rew: np.ndarray,
    t: np.ndarray,
    max_steps: int,
    off: np.ndarray,
    wiped: np.ndarray,
    trunc: np.ndarray,
) -> None:
    """After an engine step: clear dead entities' position/hp, record last actions and
    rewards, count the step, and flag per world ``wiped`` (a group has no agent alive) and
    ``trunc`` (``max_steps`` reached and not wiped). Everything in place."""
    B, N = act.shape
    M = alive.shape[1]
    G = off.shape[0] - 1
    for b in range(B):
        t[b] += 1
        for i in range(N):
            a = alive[b, i]
            prev[b, i] = act[b, i] if a else -1
            last_rew[b, i] = rew[b, i] if a else np.float32(0.0)
        for j in range(M):
            if not alive[b, j]:
                pos[b, j, 0] = -1
                pos[b, j, 1] = -1
                hp[b, j] = 0.0
        w = False
        for g in range(G):
            any_alive = False
            for i in range(off[g], off[g + 1]):
                if alive[b, i]:
                    any_alive = True
                    break
            if not any_alive:
                w = True
        wiped[b] = w
        trunc[b] = (t[b] >= max_steps) and not w


@njit(cache=True, nogil=True, inline="always")
def _insert(keys: np.ndarray, count: int, key: int, k: int) -> int:
    """Insert ``key`` into the ascending ``keys[:count]``, keeping at most ``k``."""
    if count == k:
        if key >= keys[k - 1]:
            return count
        p = k - 1
    else:
        p = count
        count += 1
    while p > 0 and keys[p - 1] > key:
        keys[p] = keys[p - 1]
        p -= 1
    keys[p] = key
    return count


@njit(cache=True, nogil=True)
def fill_group(
    pos: np.ndarray,
    alive: np.ndarray,
    hp: np.ndarray,
    prev: np.ndarray,
    last_rew: np.ndarray,
    team: np.ndarray,
    rank: np.ndarray,
    unrank: np.ndarray,
    lo: int,
    hi: int,
    group_id: int,
    food_id: int,
    radius: float,
    inv_radius: float,
    nb_lo: int,
    nb_hi: int,
    a_max: int,
    inv_map: float,
    inv_rscale: float,
    is_step: bool,
    rew: np.ndarray,
    was_alive: np.ndarray,
    wiped: np.ndarray,
    trunc: np.ndarray,
    obs: np.ndarray,
    prev_oh: np.ndarray,
    nidx: np.ndarray,
    nmask: np.ndarray,
    mask: np.ndarray,
    position: np.ndarray,
    out_rew: np.ndarray,
    out_term: np.ndarray,
    out_trunc: np.ndarray,
    out_done: np.ndarray,
) -> None:
    """Write the output leaves ``[B, hi - lo, ...]`` of the group of state columns
    ``[lo, hi)``: observation, prev_action one-hot, neighbour index/mask, mask, position and
    the per-agent done flags (all False unless ``is_step``; then also the reward).
    ``rank`` / ``unrank`` (``[M]``) are this group's row of :func:`slot_ranks`."""
    B, M = alive.shape
    K = nidx.shape[2]
    n_act = prev_oh.shape[2]
    D = obs.shape[2]
    keys = np.empty(K, dtype=np.int64)
    nkeys = np.empty(K, dtype=np.int64)
    slot0 = 4 + a_max
    for b in range(B):
        for l in range(hi - lo):  # noqa: E741
            i = lo + l
            a = alive[b, i]
            mask[b, l] = a
            x, y = pos[b, i, 0], pos[b, i, 1]
            position[b, l, 0] = x
            position[b, l, 1] = y
            for c in range(n_act):
                prev_oh[b, l, c] = 0.0
            p = prev[b, i]  # in [0, n_act) or -1 (the env validates actions)
            if p >= n_act:
                p = -1  # never written out of bounds: numba does not check indices
            if p >= 0:
                prev_oh[b, l, p] = 1.0
            for c in range(D):
                obs[b, l, c] = 0.0
            own = i - nb_lo
            for k in range(K):
                nidx[b, l, k] = own
                nmask[b, l, k] = False
            if is_step:
                died = was_alive[b, i] and not a
                term = died or wiped[b]
                trn = a and trunc[b]
                out_rew[b, l, 0] = rew[b, i]
                out_term[b, l, 0] = term
                out_trunc[b, l, 0] = trn
                out_done[b, l, 0] = term or trn or not a
            else:
                out_term[b, l, 0] = False
                out_trunc[b, l, 0] = False
                out_done[b, l, 0] = False
            if not a:
                continue
            obs[b, l, 0] = hp[b, i]
            obs[b, l, 1] = x * inv_map
            obs[b, l, 2] = y * inv_map
            if p >= 0:
                obs[b, l, 3 + p] = 1.0
            obs[b, l, 3 + a_max] = last_rew[b, i] * inv_rscale
            # one pass over the entities fills both candidate lists: observation slots
            # (closest alive entities of any kind within R) and mean-action / message-passing
            # neighbours (the same rule restricted to agent columns [nb_lo, nb_hi))
            count = 0
            n_count = 0
            for j in range(M):
                if j == i or not alive[b, j]:
                    continue
                d = abs(pos[b, j, 0] - x) + abs(pos[b, j, 1] - y)
                if d < radius:
                    key = d * M + rank[j]
                    count = _insert(keys, count, key, K)
                    if nb_lo <= j < nb_hi:
                        n_count = _insert(nkeys, n_count, key, K)
            for k in range(count):
                j = unrank[keys[k] % M]
                s = slot0 + SLOT_WIDTH * k
                obs[b, l, s] = 1.0
                tj = team[j]
                if tj == group_id:
                    obs[b, l, s + 1] = 1.0
                elif tj == food_id:
                    obs[b, l, s + 3] = 1.0
                else:
                    obs[b, l, s + 2] = 1.0
                obs[b, l, s + 4] = hp[b, j]
                obs[b, l, s + 5] = (pos[b, j, 0] - x) * inv_radius
                obs[b, l, s + 6] = (pos[b, j, 1] - y) * inv_radius
            for k in range(n_count):
                nidx[b, l, k] = unrank[nkeys[k] % M] - nb_lo
                nmask[b, l, k] = True


def reference_features(
    pos: np.ndarray,
    alive: np.ndarray,
    hp: np.ndarray,
    prev: np.ndarray,
    last_rew: np.ndarray,
    team: np.ndarray,
    food_id: int,
    n_agents: int,
    row_radius: np.ndarray,
    nb_lo: np.ndarray,
    nb_hi: np.ndarray,
    k: int,
    a_max: int,
    inv_map: float,
    inv_rscale: float,
    ranks: tuple[np.ndarray, np.ndarray] | None = None,
) -> dict[str, np.ndarray]:
    """The leaves of :func:`fill_group` for all agents ``[B, N, ...]``, in plain numpy.

    Args:
        pos, alive, hp: ``[B, M, 2]`` int, ``[B, M]`` bool, ``[B, M]`` float state of the M
            entities (agents of all groups in group order, then food); dead ones have
            position -1 and hp 0.
        prev, last_rew: ``[B, N]`` previous action (-1: none) and reward of the N agents.
        team: ``[M]`` group number per entity column.
        food_id: the team number of food columns (the number of groups).
        n_agents: N.
        row_radius: ``[N]`` radius R of each agent's group.
        nb_lo, nb_hi: ``[N]`` range of agent columns that are each agent's candidate
            neighbours.
        k, a_max: slots per agent, largest action count.
        inv_map, inv_rscale: ``1 / (map_size - 1)`` and ``1 / reward_scale``.
        ranks: ``(rank, unrank)`` of :func:`slot_ranks` (``None``: column order).
    """
    B, M = alive.shape
    N = n_agents
    x, y = pos[..., 0], pos[..., 1]
    d = np.abs(x[:, :N, None] - x[:, None, :]) + np.abs(y[:, :N, None] - y[:, None, :])
    cols = np.arange(M)
    rows = np.arange(N)
    ok = alive[:, :N, None] & alive[:, None, :] & (rows[:, None] != cols[None, :])
    ok &= d < row_radius[None, :, None]
    if ranks is None:
        rank = unrank = np.broadcast_to(cols, (N, M))
    else:  # per agent row: its group's ranks (agent rows are columns 0..N-1, team[:N])
        rank, unrank = ranks[0][team[:N]], ranks[1][team[:N]]
    key = np.where(ok, d * M + rank[None], np.iinfo(np.int64).max)
    order = np.sort(key, axis=-1)
    pad = max(k - M, 0)
    order = np.pad(order, ((0, 0), (0, 0), (0, pad)), constant_values=np.iinfo(np.int64).max)
    order = order[..., :k]
    valid = order != np.iinfo(np.int64).max
    row_unrank = np.broadcast_to(unrank[None], (B, N, M))
    idx = np.where(valid, np.take_along_axis(row_unrank, np.where(valid, order % M, 0), -1), 0)
    flat = idx + (np.arange(B) * M)[:, None, None]
    t = team[idx]
    row_team = team[:N][None, :, None]
    slots = np.zeros((B, N, k, SLOT_WIDTH), dtype=np.float32)
    slots[..., 0] = valid
    slots[..., 1] = valid & (t == row_team)
    slots[..., 3] = valid & (t == food_id)
    slots[..., 2] = valid & ~slots[..., 1].astype(bool) & ~slots[..., 3].astype(bool)
    slots[..., 4] = np.where(valid, hp.reshape(-1)[flat], 0.0)
    inv_r = (1.0 / row_radius).astype(np.float32)[None, :, None].astype(np.float64)
    slots[..., 5] = np.where(valid, (x.reshape(-1)[flat] - x[:, :N, None]) * inv_r, 0.0)
    slots[..., 6] = np.where(valid, (y.reshape(-1)[flat] - y[:, :N, None]) * inv_r, 0.0)
    eye = np.vstack([np.eye(a_max, dtype=np.float32), np.zeros((1, a_max), np.float32)])
    prev_oh = eye[prev]
    own = np.concatenate(
        [
            hp[:, :N, None],
            (x[:, :N, None] * np.float64(inv_map)),
            (y[:, :N, None] * np.float64(inv_map)),
            prev_oh,
            last_rew[..., None] * np.float32(inv_rscale),
        ],
        -1,
    ).astype(np.float32)
    obs = np.concatenate([own, slots.reshape(B, N, k * SLOT_WIDTH)], -1)
    obs = np.where(alive[:, :N, None], obs, 0.0).astype(np.float32)
    # neighbours: the same rule over the candidate agent columns
    in_range = (cols[None, :N] >= nb_lo[:, None]) & (cols[None, :N] < nb_hi[:, None])
    nkey = np.where(ok[:, :, :N] & in_range[None], key[:, :, :N], np.iinfo(np.int64).max)
    norder = np.pad(
        np.sort(nkey, axis=-1),
        ((0, 0), (0, 0), (0, max(k - N, 0))),
        constant_values=np.iinfo(np.int64).max,
    )[..., :k]
    nmask = norder != np.iinfo(np.int64).max
    own_idx = (rows - nb_lo)[None, :, None]
    ncol = np.take_along_axis(row_unrank, np.where(nmask, norder % M, 0), -1)
    nidx = np.where(nmask, ncol - nb_lo[None, :, None], own_idx)
    return {
        "observation": obs,
        "mask": alive[:, :N].copy(),
        "prev_action": prev_oh,
        "neighbor_index": nidx,
        "neighbor_mask": nmask,
        "position": pos[:, :N].copy(),
    }
