"""Small tensor helpers shared by the modules (not part of the public API)."""

from __future__ import annotations

import weakref
from collections.abc import Callable
from typing import NamedTuple

import torch

# Derived index tensors (checked flat neighbour ids, real-slot ids), memoised per source tensor:
# the GAT, the hard attention and the mean action of one network pass read the same
# ``neighbor_index`` / ``neighbor_mask`` objects, and each used to re-check the index (a host
# sync), re-offset it and re-run ``nonzero`` (another sync). An entry is valid while its source
# tensors are alive and unmodified (same object, same ``_version``); it is dropped with them.
_MEMO: dict[tuple, tuple[tuple[weakref.ref, ...], tuple[int, ...], object]] = {}


def _memo(kind: str, sources: tuple[torch.Tensor, ...], extra: object, compute: Callable):
    """``compute()``, memoised on the identity and version of ``sources`` (and ``extra``)."""
    try:
        versions = tuple(t._version for t in sources)
    except RuntimeError:  # inference-mode tensors have no version counter: no memo
        return compute()
    key = (kind, *(id(t) for t in sources), extra)
    hit = _MEMO.get(key)
    if (
        hit is not None
        and hit[1] == versions
        and all(r() is t for r, t in zip(hit[0], sources, strict=True))
    ):
        return hit[2]
    value = compute()

    def drop(_ref: weakref.ref, key: tuple = key) -> None:
        _MEMO.pop(key, None)

    _MEMO[key] = (tuple(weakref.ref(t, drop) for t in sources), versions, value)
    return value


def check_neighbor_index(index: torch.Tensor, pool: int) -> None:
    """Raise a one-line ``ValueError`` unless ``index`` is a usable ``[*B, n, K]`` neighbour
    index into ``pool`` agents: integer, ``K >= 1`` and every entry in ``[0, pool)``.

    Unused slots must hold a valid index (the convention is the agent's own index, with
    ``neighbor_mask`` False): ``-1`` or ``pool`` would silently read another world's agent
    once the worlds are flattened together.
    """
    if index.dtype not in (torch.int64, torch.int32):
        raise ValueError(f"neighbor_index must be int64, got {index.dtype}")
    if index.ndim < 2 or index.shape[-1] == 0:
        raise ValueError(
            f"neighbor_index of shape {tuple(index.shape)} has no neighbour slots (K = 0): use "
            "K >= 1; an agent without neighbours has its neighbor_mask all False"
        )
    lo, hi = torch.aminmax(index)
    if lo < 0 or hi >= pool:
        raise ValueError(
            f"neighbor_index holds {int(lo)}..{int(hi)}, outside [0, {pool}): pad unused slots "
            "with the agent's own index and neighbor_mask False, not -1 or n"
        )


def flat_neighbor_index(index: torch.Tensor, pool: int) -> torch.Tensor:
    """``[*B, n, K]`` indices into a pool of ``pool`` agents per world -> flat ``[*B*n*K]``
    row ids into the pool flattened over its leading dims (``values.reshape(-1, D)``).
    Checks ``index`` first (:func:`check_neighbor_index`). Memoised per ``index`` tensor
    (see :data:`_MEMO`): the modules of one network pass share the result."""
    return _memo("flat", (index,), pool, lambda: _flat_neighbor_index(index, pool))


def _flat_neighbor_index(index: torch.Tensor, pool: int) -> torch.Tensor:
    check_neighbor_index(index, pool)
    n, k = index.shape[-2:]
    worlds = index.numel() // (n * k)
    if worlds == 1:
        return index.reshape(-1)
    offsets = torch.arange(0, worlds * pool, pool, device=index.device).view(worlds, 1, 1)
    return (index.reshape(worlds, n, k) + offsets).reshape(-1)


class NeighborPairs(NamedTuple):
    """The real ``(batch, agent, slot)`` neighbour slots of an index and its mask.

    Attributes:
        flat_index: :func:`flat_neighbor_index` of the index, ``[*B*n*K]``.
        pairs: flat ids of the slots with ``neighbor_mask`` True, ``[P]``.
        rows: the agent row of each pair, ``pairs // K`` (into the ``[*B*n]`` agents).
        source: the flat pool row each pair reads, ``flat_index[pairs]``.
    """

    flat_index: torch.Tensor
    pairs: torch.Tensor
    rows: torch.Tensor
    source: torch.Tensor


def neighbor_pairs(index: torch.Tensor, mask: torch.Tensor, pool: int) -> NeighborPairs:
    """:class:`NeighborPairs` of ``index`` ``[*B, n, K]`` (into ``pool`` agents per world) and
    ``mask``, memoised per (``index``, ``mask``) pair of tensors (one ``nonzero``, which syncs
    with the host on a GPU, per network pass instead of one per module)."""

    def compute() -> NeighborPairs:
        flat = flat_neighbor_index(index, pool)
        pairs = mask.reshape(-1).nonzero().squeeze(-1)
        return NeighborPairs(flat, pairs, pairs // index.shape[-1], flat.index_select(0, pairs))

    return _memo("pairs", (index, mask), pool, compute)


def gather_neighbors(
    values: torch.Tensor,
    index: torch.Tensor,
    pairs: torch.Tensor | None = None,
    flat_index: torch.Tensor | None = None,
) -> torch.Tensor:
    """Gather per-agent rows for each neighbour slot.

    Args:
        values: ``[*B, n_pool, D]`` features of the agents that neighbours index into.
        index: ``[*B, n, K]`` int64 indices into ``n_pool``.
        pairs: optional ``[P]`` flat ids into ``index`` (``(batch, agent, slot)`` flattened):
            gather only those slots.
        flat_index: :func:`flat_neighbor_index` of ``index``, if already computed.

    Returns:
        ``[*B, n, K, D]``, or ``[P, D]`` with ``pairs``.
    """
    dim = values.shape[-1]
    flat = values.reshape(-1, dim)
    # index_select on the flattened pool is faster than torch.gather with an expanded index
    if flat_index is None:
        flat_index = flat_neighbor_index(index, values.shape[-2])
    if pairs is not None:
        return flat.index_select(0, flat_index.index_select(0, pairs))
    return flat.index_select(0, flat_index).reshape(*index.shape, dim)
