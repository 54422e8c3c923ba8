"""Checkpoints: networks, target networks, optimizers, counters, RNG and the config; the
``last.pt`` of a run also holds its run state (replay buffers, worlds, collector, ...; see
:mod:`gamfq_trl.training.run_state`) so that a resumed run continues exactly.

Writes are atomic and durable: the state goes to ``<name>.tmp``, is fsynced, and only then
renamed over ``<name>``; with ``keep_previous`` the replaced file stays as ``<stem>.prev.pt``
(a hard link, so ``<name>`` never disappears). A failed write (full disk, ...) removes its
temporary file and leaves both files as they were.
"""

from __future__ import annotations

import os
import random
import re
import shutil
import sys
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from gamfq_trl.algorithms import GroupAgent

CHECKPOINT_DIR = "checkpoints"


class CheckpointWriteError(OSError):
    """A checkpoint could not be written; the previous one is untouched."""


def previous_path(path: str | Path) -> Path:
    """Where :func:`save_checkpoint` keeps the checkpoint that ``path`` replaced."""
    path = Path(path)
    return path.with_name(f"{path.stem}.prev{path.suffix}")


def rng_state() -> dict[str, Any]:
    """The global RNG states: python, numpy, torch (and CUDA when it is initialised)."""
    state = {
        "python": random.getstate(),
        "numpy": np.random.get_state(),
        "torch": torch.get_rng_state(),
    }
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def save_checkpoint(
    path: str | Path,
    agents: dict[str, GroupAgent],
    counters: dict[str, Any],
    config: dict,
    extra: dict[str, Any] | None = None,
    keep_previous: bool = False,
) -> Path:
    """Write a checkpoint atomically (a crash or a failed write mid-way never corrupts the
    previous one); with ``keep_previous`` the replaced checkpoint stays at
    :func:`previous_path`.

    ``extra`` entries (e.g. the opponent pool, the run state) are stored at the top level.
    Raises :class:`CheckpointWriteError` (an ``OSError``) with a one-line message when the
    file cannot be written."""
    path = Path(path)
    state = {
        "format": 1,
        "config": config,
        "counters": dict(counters),
        "groups": agents_state(agents),
        "rng": rng_state(),
        **(extra or {}),
    }
    write_atomic(state, path, keep_previous)
    return path


def agents_state(agents: dict[str, GroupAgent]) -> dict[str, Any]:
    """Group -> its loss module's state (networks and target) and optimizer state: a
    checkpoint's ``"groups"`` entry, read back by :func:`load_agents`."""
    return {
        g: {
            "loss": a.loss.state_dict(),
            "optimizer": a.optimizer.state_dict() if a.optimizer else None,
        }
        for g, a in agents.items()
    }


def write_atomic(obj: Any, path: Path, keep_previous: bool = False) -> None:
    """``torch.save`` ``obj`` to ``path`` via a fsynced temporary file and a rename."""
    tmp = path.with_name(path.name + ".tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(tmp, "wb") as f:
            torch.save(obj, f)
            f.flush()
            os.fsync(f.fileno())
        if keep_previous and path.exists():
            _keep_previous(path)
        os.replace(tmp, path)
        _fsync_dir(path.parent)
    except (OSError, RuntimeError) as err:
        # torch's zip writer reports a full disk as a RuntimeError ("unexpected pos ...")
        tmp.unlink(missing_ok=True)
        reason = getattr(err, "strerror", None) or str(err).strip().splitlines()[0]
        message = f"could not write checkpoint {path} ({reason}); the previous checkpoint is kept"
        code = getattr(err, "errno", None)
        raise (
            CheckpointWriteError(code, message) if code else CheckpointWriteError(message)
        ) from err
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def _keep_previous(path: Path) -> None:
    prev = previous_path(path)
    prev_tmp = prev.with_name(prev.name + ".tmp")
    prev_tmp.unlink(missing_ok=True)
    try:
        os.link(path, prev_tmp)  # `path` stays in place until the caller's rename
    except OSError:  # no hard links on this file system
        shutil.copyfile(path, prev_tmp)
    os.replace(prev_tmp, prev)


def _fsync_dir(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:  # pragma: no cover - e.g. Windows
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover - some file systems refuse
        pass
    finally:
        os.close(fd)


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


def read_last_checkpoint(ckpt_dir: str | Path) -> tuple[dict[str, Any], Path]:
    """The state of ``<ckpt_dir>/last.pt``, or of ``last.prev.pt`` (with a one-line warning on
    stderr) when ``last.pt`` is missing or unreadable; returns the state and the file read.

    Raises the one-line error about ``last.pt`` when neither can be read."""
    last = Path(ckpt_dir) / "last.pt"
    try:
        return read_checkpoint(last), last
    except (FileNotFoundError, ValueError) as err:
        prev = previous_path(last)
        if not prev.is_file():
            raise
        try:
            state = read_checkpoint(prev)
        except ValueError:
            raise err from None
        print(f"warning: {err}; resuming from {prev} instead", file=sys.stderr)
        return state, prev


def load_agents(
    state: dict[str, Any], agents: dict[str, GroupAgent], optimizers: bool = True
) -> None:
    """Restore networks (and optimizers) of ``agents`` from a checkpoint dict."""
    missing = sorted(set(agents) - set(state["groups"]))
    if missing:
        raise ValueError(f"checkpoint has no group(s) {missing}; it has {sorted(state['groups'])}")
    for g, agent in agents.items():
        saved = state["groups"][g]["loss"]
        agent.loss.load_state_dict(named_keys(saved, agent.loss.state_dict().keys()))
        opt_state = state["groups"][g]["optimizer"]
        if optimizers and agent.optimizer is not None and opt_state is not None:
            agent.optimizer.load_state_dict(opt_state)


_POSITION = re.compile(r"\d+")
_NAME = re.compile(r"[A-Za-z_]\w*")


def named_keys(saved: Mapping[str, Any], expected: Iterable[str]) -> Mapping[str, Any]:
    """``saved`` with the keys of a checkpoint written before the networks' modules were
    named (``q_network_params.module.3.module.att_self``) renamed to the ``expected`` ones
    (``q_network_params.module.hard_attention.module.att_self``); any other ``saved`` as is.

    The modules kept their order, so the i-th saved key becomes the i-th expected one where
    the two differ only in positions (``module.<i>.``) the new key names."""
    expected = list(expected)
    if list(saved) == expected or len(saved) != len(expected):
        return saved
    renamed = {}
    for old, new in zip(saved, expected, strict=True):
        a, b = old.split("."), new.split(".")
        if len(a) != len(b) or not all(
            x == y or (_POSITION.fullmatch(x) and _NAME.fullmatch(y) and i and a[i - 1] == "module")
            for i, (x, y) in enumerate(zip(a, b, strict=True))
        ):
            return saved  # not the old layout of this network: let load_state_dict say so
        renamed[new] = saved[old]
    return renamed


def restore_rng(state: dict[str, Any]) -> None:
    """Restore the RNG states saved by :func:`save_checkpoint` (python and CUDA when saved)."""
    rng = state["rng"]
    torch.set_rng_state(rng["torch"])
    np.random.set_state(rng["numpy"])
    if "python" in rng:
        random.setstate(rng["python"])
    if "cuda" in rng and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(rng["cuda"])
