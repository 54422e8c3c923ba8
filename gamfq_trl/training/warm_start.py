"""Start a run from another run's trained networks (``train.init_from``).

A warm start copies the networks (online and target) of a finished run into a new run and
trains on from there with a fresh optimizer, fresh counters and a fresh exploration
schedule. Its use here: a team trained on battle plays Battle-Gathering better than any team
trained there from scratch (docs/learning.md, "Battle-trained weights on Battle-Gathering"),
so a Battle-Gathering run can start from battle weights.

The two tasks' networks differ in one place: the Battle-Gathering view grid has the food
group's channels after the wall and the two teams' (the canonical order of
:func:`gamfq_trl.envs.batched.view_channel_order`), so the first layer over the flattened
view has more input columns. :func:`widen` keeps the saved columns and gives the new ones zero
weights: at the start the network ignores the food and plays exactly as the saved one did.
Any other difference in shape is an error naming the parameter.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch

from gamfq_trl.algorithms import GroupAgent
from gamfq_trl.training.checkpoint import (
    CHECKPOINT_DIR,
    load_agents,
    named_keys,
    read_checkpoint,
)

__all__ = ["init_from_checkpoint", "resolve_init_checkpoint", "widen"]

INIT_CHECKPOINTS = ("final.pt", "last.pt")
"""The checkpoint a run directory given to ``train.init_from`` stands for: the first that exists."""


def resolve_init_checkpoint(path: str | Path) -> Path:
    """The checkpoint file behind ``path``: a ``.pt`` file as is, a run directory's
    ``checkpoints/final.pt`` (else ``last.pt``). Raises ``FileNotFoundError`` naming the path."""
    path = Path(path)
    if path.is_file():
        return path
    for name in INIT_CHECKPOINTS:
        candidate = path / CHECKPOINT_DIR / name
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(
        f"train.init_from={path}: no checkpoint there (expected a .pt file or a run directory "
        f"with {CHECKPOINT_DIR}/{' or '.join(INIT_CHECKPOINTS)})"
    )


def widen(saved: torch.Tensor, shape: torch.Size, name: str) -> torch.Tensor:
    """``saved`` fitted to ``shape``: as is when the shapes agree; a 2-D weight with fewer
    input columns gets zero columns appended (inputs added at the end of a flattened input,
    such as the food channels of the view grid, start with no effect). Anything else raises
    ``ValueError`` naming ``name`` and both shapes.

    Example:
        >>> w = widen(torch.ones(2, 3), torch.Size([2, 5]), "w")
        >>> w.tolist()
        [[1.0, 1.0, 1.0, 0.0, 0.0], [1.0, 1.0, 1.0, 0.0, 0.0]]
    """
    if saved.shape == shape:
        return saved
    if saved.dim() == len(shape) == 2 and saved.shape[0] == shape[0] and saved.shape[1] < shape[1]:
        out = saved.new_zeros(shape)
        out[:, : saved.shape[1]] = saved
        return out
    raise ValueError(
        f"train.init_from: parameter {name} has shape {tuple(saved.shape)} in the checkpoint "
        f"and {tuple(shape)} here; only a first layer with more input columns can be widened "
        "(same network options, e.g. algo.hidden, are needed)"
    )


def init_from_checkpoint(
    path: str | Path, agents: dict[str, GroupAgent], algo: str
) -> dict[str, Any]:
    """Load the networks of the checkpoint at ``path`` (see :func:`resolve_init_checkpoint`)
    into ``agents``; optimizers are left fresh. Returns ``{"checkpoint": file, "task": the
    source run's task, "widened": [parameter names given zero input columns]}``.

    Raises ``ValueError`` when the source was trained with another algorithm, has other
    groups, or has parameters of other shapes (one line, naming the value)."""
    file = resolve_init_checkpoint(path)
    state = read_checkpoint(file)
    config = state.get("config", {})
    source_algo = config.get("algo", {}).get("name")
    if source_algo != algo:
        raise ValueError(
            f"train.init_from={path}: trained with algo={source_algo}, this run is algo={algo}; "
            "start from a run of the same algorithm"
        )
    missing = sorted(set(agents) - set(state["groups"]))
    if missing:
        raise ValueError(
            f"train.init_from={path}: it has groups {sorted(state['groups'])}, not {missing} "
            "(a warm start needs the same groups: battle <-> battle_gathering)"
        )
    widened: set[str] = set()
    groups = {}
    for g, agent in agents.items():
        expected = agent.loss.state_dict()
        saved = named_keys(state["groups"][g]["loss"], expected.keys())
        if set(saved) != set(expected):
            extra = sorted(set(saved) ^ set(expected))[:3]
            raise ValueError(
                f"train.init_from={path}: its networks differ from this run's in {extra}; "
                "use the same algo options"
            )
        fitted = {key: widen(value, expected[key].shape, key) for key, value in saved.items()}
        widened.update(key for key in saved if fitted[key] is not saved[key])
        groups[g] = {"loss": fitted, "optimizer": None}
    load_agents({"groups": groups}, agents, optimizers=False)
    return {
        "checkpoint": str(file),
        "task": config.get("env", {}).get("task"),
        "widened": sorted(widened),
    }
