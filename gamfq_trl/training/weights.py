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

Averaging goes one step further: :func:`average_snapshots` (``train.average_last=N``, or
``scripts/average_snapshots.py``) writes ``checkpoints/averaged.pt``, the mean of the
networks of the run's last ``N`` snapshots (stochastic weight averaging over snapshots,
both the online and the target copies), played with ``--which averaged``.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import torch
from torch import nn

from gamfq_trl.algorithms import GroupAgent
from gamfq_trl.training.checkpoint import read_checkpoint, write_atomic

__all__ = [
    "EVAL_WEIGHTS",
    "average_snapshots",
    "average_states",
    "has_target_weights",
    "load_target_weights",
    "snapshot_files",
    "target_weights",
]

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


def average_states(states: list[dict[str, Any]]) -> dict[str, Any]:
    """A checkpoint dict whose network tensors (every floating-point entry of each group's
    loss state: online and target weights) are the mean over ``states``; everything else
    (config, counters, ...) is the last state's, without optimizer states. ``states`` must
    come from one run (same groups and keys)."""
    if not states:
        raise ValueError("average_states needs at least one checkpoint")
    last = states[-1]
    groups = {}
    for g, gs in last["groups"].items():
        loss = {}
        for key, value in gs["loss"].items():
            if torch.is_tensor(value) and value.is_floating_point():
                loss[key] = sum(s["groups"][g]["loss"][key] for s in states) / len(states)
            else:
                loss[key] = value
        groups[g] = {"loss": loss, "optimizer": None}
    out = {k: v for k, v in last.items() if k not in ("groups", "run", "pool")}
    out["groups"] = groups
    return out


def snapshot_files(ckpt_dir: str | Path) -> list[Path]:
    """A run's policy snapshots ``epNNNNN.pt``, in episode order."""
    found = [p for p in Path(ckpt_dir).glob("ep*.pt") if re.fullmatch(r"ep\d+", p.stem)]
    return sorted(found, key=lambda p: int(p.stem[2:]))


def average_snapshots(ckpt_dir: str | Path, last: int, name: str = "averaged.pt") -> Path:
    """Write ``<ckpt_dir>/<name>``: :func:`average_states` of the last ``last`` snapshots
    (``train.snapshot_every``). Raises a one-line ``ValueError`` when there are none."""
    ckpt_dir = Path(ckpt_dir)
    if last < 1:
        raise ValueError(f"average over last={last} snapshots: must be >= 1")
    files = snapshot_files(ckpt_dir)[-last:]
    if not files:
        raise ValueError(
            f"{ckpt_dir}: no snapshots epNNNNN.pt to average (train with train.snapshot_every > 0)"
        )
    state = average_states([read_checkpoint(f) for f in files])
    state["averaged_from"] = [f.stem for f in files]
    path = ckpt_dir / name
    write_atomic(state, path)
    return path
