"""Which weights the greedy policy plays with outside training (``train.eval_weights``).

A Q-learning run keeps two copies of its network: the online one, which every mini-batch
moves, and the target one, moved towards it by ``tau`` after every mini-batch (a Polyak
average of the online weights over the last ~1/tau mini-batches, ~30 episodes with the
defaults). In self-play the online network's greedy policy swings from one snapshot to the
next (docs/learning.md "Holding the gains"); the averaged weights swing less.
``train.eval_weights=target`` makes the in-training evaluation, ``best.pt`` and every later
face-off of the run play with the target weights; ``online`` (the usual reading of a DQN run)
plays with the online ones. Only what is played changes: learning always acts with the
online network.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import torch
from torch import nn

from gamfq_trl.algorithms import GroupAgent

__all__ = ["EVAL_WEIGHTS", "has_target_weights", "load_target_weights", "target_weights"]

EVAL_WEIGHTS = ("online", "target")
"""Values of ``train.eval_weights``."""


def _pairs(loss: nn.Module) -> list[tuple[nn.Module, nn.Module]]:
    """(online, target) parameter containers of a torchrl loss: ``X_params`` with its
    ``target_X_params`` (what ``LossModule.convert_to_functional`` creates)."""
    children = dict(loss.named_children())
    out = []
    for name, target in children.items():
        if name.startswith("target_") and name.endswith("_params"):
            online = children.get(name[len("target_") :])
            if online is not None:
                out.append((online, target))
    return out


def has_target_weights(agent: GroupAgent) -> bool:
    """Whether ``agent``'s loss keeps a target copy of its network."""
    return bool(_pairs(agent.loss))


def _owners(agents: dict[str, GroupAgent]) -> list[GroupAgent]:
    # a group that shares another's network has the owner's loss: copy each loss once
    seen, out = set(), []
    for agent in agents.values():
        if id(agent.loss) not in seen:
            seen.add(id(agent.loss))
            out.append(agent)
    return out


@torch.no_grad()
def load_target_weights(agents: dict[str, GroupAgent]) -> None:
    """Overwrite every agent's online weights with its target weights (for a loaded run that
    only plays). Raises a one-line ``ValueError`` for an agent without target weights."""
    for agent in _owners(agents):
        pairs = _pairs(agent.loss)
        if not pairs:
            raise ValueError(
                f"eval_weights='target': group {agent.group!r}'s loss "
                f"({type(agent.loss).__name__}) has no target network; use 'online'"
            )
        for online, target in pairs:
            for key, value in online.items(True, True):
                value.copy_(target.get(key))


@contextmanager
def target_weights(agents: dict[str, GroupAgent]) -> Iterator[None]:
    """Play with the target weights inside the block; the online weights are restored
    exactly afterwards (also on an exception)."""
    saved = []
    with torch.no_grad():
        for agent in _owners(agents):
            for online, _ in _pairs(agent.loss):
                saved.append((online, {k: v.clone() for k, v in online.items(True, True)}))
    try:
        load_target_weights(agents)
        yield
    finally:
        with torch.no_grad():
            for online, values in saved:
                for key, value in online.items(True, True):
                    value.copy_(values[key])
