"""Checkpoints: networks, target networks, optimizers, counters, RNG and the config."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import torch

from gamfq_trl.algorithms import GroupAgent

CHECKPOINT_DIR = "checkpoints"


def save_checkpoint(
    path: str | Path,
    agents: dict[str, GroupAgent],
    counters: dict[str, Any],
    config: dict,
    extra: dict[str, Any] | None = None,
) -> Path:
    """Write a checkpoint atomically (a crash mid-write never corrupts the previous one).

    ``extra`` entries (e.g. the opponent pool) are stored at the top level."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {
        "format": 1,
        "config": config,
        "counters": dict(counters),
        "groups": {
            g: {
                "loss": a.loss.state_dict(),
                "optimizer": a.optimizer.state_dict() if a.optimizer else None,
            }
            for g, a in agents.items()
        },
        "rng": {"torch": torch.get_rng_state(), "numpy": np.random.get_state()},
        **(extra or {}),
    }
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(state, tmp)
    os.replace(tmp, path)
    return path


def read_checkpoint(path: str | Path) -> dict[str, Any]:
    """Load a checkpoint dict, with a one-line error naming the path when it is not one."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no checkpoint at {path} (expected a .pt written by training)")
    try:
        state = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as err:  # torch raises several types for truncated or foreign files
        raise ValueError(f"{path} is not a readable gamfq_trl checkpoint ({err})") from None
    if not isinstance(state, dict) or state.get("format") != 1 or "groups" not in state:
        raise ValueError(f"{path} is not a gamfq_trl checkpoint (missing format/groups)")
    return state


def load_agents(state: dict[str, Any], agents: dict[str, GroupAgent], optimizers: bool = True):
    """Restore networks (and optimizers) of ``agents`` from a checkpoint dict."""
    missing = sorted(set(agents) - set(state["groups"]))
    if missing:
        raise ValueError(f"checkpoint has no group(s) {missing}; it has {sorted(state['groups'])}")
    for g, agent in agents.items():
        agent.loss.load_state_dict(state["groups"][g]["loss"])
        opt_state = state["groups"][g]["optimizer"]
        if optimizers and agent.optimizer is not None and opt_state is not None:
            agent.optimizer.load_state_dict(opt_state)


def restore_rng(state: dict[str, Any]) -> None:
    """Restore torch and numpy RNG states saved by :func:`save_checkpoint`."""
    torch.set_rng_state(state["rng"]["torch"])
    np.random.set_state(state["rng"]["numpy"])
