"""Do prey flee? A one-step diagnostic of predator-prey's prey moves.

For every alive prey and step, compare the distance to the nearest living predator after
the chosen move (on the positions the move was chosen on, ignoring collisions) with the
distance now and with the best move's:

* **closer**: the move brings the prey nearer the nearest predator than staying would;
* **best**: the move reaches the largest distance any allowed move reaches (what the
  ``scripted`` prey always does);
* **gap**: the best move's distance minus the chosen one's, in cells.

A barred move (into the wall or onto a predator) counts as staying.

Against the ``scripted`` predators a uniformly random prey moves closer on about half of its
steps and the ``scripted`` prey never does; a learned prey in between has learned part of
fleeing. Allowed moves stay inside the playable interior and off the predators' cells, as
the ``scripted`` prey's (:class:`~gamfq_trl.evaluation.opponents.ScriptedPolicy`).

>>> counts = flee_counts(td, table, predator_width=2, map_size=28)  # doctest: +SKIP
>>> flee_rates(counts)                                              # doctest: +SKIP
{'closer': 0.38, 'best': 0.2, 'gap': 1.27}
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from tensordict import TensorDictBase

from .actions import ActionTable
from .opponents import block_distance

__all__ = [
    "FleeCounts",
    "count_moves",
    "flee_counts",
    "flee_rates",
    "move_distances",
    "move_value_gaps",
]


class FleeCounts(NamedTuple):
    """Sums over alive prey-steps: ``steps``, ``closer`` and ``best`` moves (see the module
    docstring), ``gap`` (cells, summed)."""

    steps: int
    closer: int
    best: int
    gap: float

    def __add__(self, other: FleeCounts) -> FleeCounts:  # type: ignore[override]
        return FleeCounts(*(a + b for a, b in zip(self, other, strict=True)))


def move_distances(
    td: TensorDictBase,
    table: ActionTable,
    predator_width: int,
    map_size: int,
    prey: str = "prey",
    predator: str = "predator",
) -> tuple[torch.Tensor, torch.Tensor]:
    """The distance to the nearest living predator after each of the prey's moves, on the
    positions of ``td`` (root ``(prey, "position" | "mask")`` and the predators' position and
    mask, any leading batch shape): ``[..., n_prey, n_moves]``, -1 for a barred move (out
    of the playable interior or onto a predator); and the mask of the prey that count
    (alive, a living predator on the map, not on a predator's cell). ``table`` is the
    prey's action table (:func:`~gamfq_trl.evaluation.actions.action_table` ``("prey")``
    for the reference task)."""
    pos = td.get((prey, "position")).long()
    mask = td.get((prey, "mask")).bool()
    epos = td.get((predator, "position")).long()
    emask = td.get((predator, "mask")).bool() & (epos >= 0).all(-1)
    moves = torch.tensor(table.moves, dtype=torch.int64, device=pos.device)  # [nm, 2]
    new = pos[..., :, None, :] + moves  # [..., n, nm, 2]
    dist = block_distance(epos[..., None, None, :, :], predator_width, new[..., None, :])
    dist = dist.masked_fill(~emask[..., None, None, :], float("inf")).amin(-1)  # [..., n, nm]
    inside = ((new >= 1) & (new <= map_size - 2)).all(-1)
    dist = dist.masked_fill(~inside | (dist == 0), -1.0)  # barred moves
    counted = mask & emask.any(-1, keepdim=True) & (dist[..., table.stay] >= 0)
    return dist, counted


def flee_counts(
    td: TensorDictBase,
    table: ActionTable,
    predator_width: int,
    map_size: int,
    prey: str = "prey",
    predator: str = "predator",
) -> FleeCounts:
    """Count the prey moves of ``td`` (root ``(prey, "position" | "mask" | "action")`` and the
    predators' position and mask, any leading batch shape): see the module docstring and
    :func:`move_distances`."""
    dist, counted = move_distances(td, table, predator_width, map_size, prey, predator)
    return count_moves(dist, counted, td.get((prey, "action")), table)


def count_moves(
    dist: torch.Tensor, counted: torch.Tensor, action: torch.Tensor, table: ActionTable
) -> FleeCounts:
    """:func:`flee_counts` from :func:`move_distances`' output and the prey's ``action``
    ``[..., n]`` (for callers that also need the distances)."""
    action = action.long()
    n_moves = len(table.moves)
    chosen = dist.gather(-1, action.clamp(0, n_moves - 1)[..., None])[..., 0]
    now, best = dist[..., table.stay], dist.amax(-1)
    chosen = torch.where(chosen < 0, now, chosen)  # a barred move leaves the prey in place
    counted = counted & (action < n_moves)
    return FleeCounts(
        steps=int(counted.sum()),
        closer=int((counted & (chosen < now)).sum()),
        best=int((counted & (chosen >= best)).sum()),
        gap=float((best - chosen)[counted].sum()),
    )


def move_value_gaps(q: torch.Tensor, dist: torch.Tensor, counted: torch.Tensor) -> dict[str, float]:
    """How a Q network ranks the farthest moves: ``q`` ``[..., n, n_moves]`` its action values,
    ``dist`` and ``counted`` from :func:`move_distances`. Sums over the counted agents (divide
    by ``steps``): ``lead``, the best allowed move's value minus the best farthest move's (0
    when a farthest move is greedy); ``spread``, the best allowed move's value minus the
    worst's; ``scale``, the best allowed move's absolute value."""
    allowed = dist >= 0
    farthest = allowed & (dist >= dist.amax(-1, keepdim=True))
    q = q[..., : dist.shape[-1]].float()
    best = q.masked_fill(~allowed, float("-inf")).amax(-1)
    worst = q.masked_fill(~allowed, float("inf")).amin(-1)
    best_far = q.masked_fill(~farthest, float("-inf")).amax(-1)
    keep = counted & farthest.any(-1)
    return {
        "steps": int(keep.sum()),
        "lead": float((best - best_far)[keep].sum()),
        "spread": float((best - worst)[keep].sum()),
        "scale": float(best[keep].abs().sum()),
    }


def flee_rates(counts: FleeCounts) -> dict[str, float]:
    """``closer`` and ``best`` as fractions of the counted steps, ``gap`` as the mean; empty
    when no step was counted."""
    if counts.steps == 0:
        return {}
    n = float(counts.steps)
    return {"closer": counts.closer / n, "best": counts.best / n, "gap": counts.gap / n}
