"""Small tensor helpers shared by the modules (not part of the public API)."""

from __future__ import annotations

import torch


def gather_neighbors(
    values: torch.Tensor, index: torch.Tensor, pairs: torch.Tensor | None = None
) -> torch.Tensor:
    """Gather per-agent rows for each neighbour slot.

    Args:
        values: ``[*B, n_pool, D]`` features of the agents that neighbours index into.
        index: ``[*B, n, K]`` int64 indices into ``n_pool``.
        pairs: optional ``[P]`` flat ids into ``index`` (``(batch, agent, slot)`` flattened):
            gather only those slots.

    Returns:
        ``[*B, n, K, D]``, or ``[P, D]`` with ``pairs``.
    """
    batch = index.shape[:-2]
    n, k = index.shape[-2:]
    pool, dim = values.shape[-2:]
    flat = values.reshape(-1, dim)
    worlds = flat.shape[0] // pool
    # index_select on the flattened pool is faster than torch.gather with an expanded index
    offsets = torch.arange(worlds, device=index.device).mul_(pool).view(worlds, 1, 1)
    flat_index = (index.reshape(worlds, n, k) + offsets).reshape(-1)
    if pairs is not None:
        return flat.index_select(0, flat_index.index_select(0, pairs))
    return flat.index_select(0, flat_index).reshape(*batch, n, k, dim)


def mlp(in_dim: int, hidden: int, out_dim: int, layers: int = 2) -> torch.nn.Sequential:
    """A ReLU MLP with ``layers`` linear layers (``layers >= 1``)."""
    mods: list[torch.nn.Module] = []
    dim = in_dim
    for _ in range(layers - 1):
        mods += [torch.nn.Linear(dim, hidden), torch.nn.ReLU()]
        dim = hidden
    mods.append(torch.nn.Linear(dim, out_dim))
    return torch.nn.Sequential(*mods)
