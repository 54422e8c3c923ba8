"""What a training run needs besides its networks to continue exactly after a resume, and the
pieces of the resume itself: trimming the logs back to the checkpoint and stopping cleanly on
SIGTERM / SIGINT.

The run state is taken at a batch boundary (after a collected batch has been learned from and
the next batch's set-up chosen), where the loop holds no other state: the collector's carrier
(the last observation of every world, carried LSTM / Dirichlet state), the worlds
(:meth:`~gamfq_trl.envs.batched.MAgentBatchedEnv.get_world_state`), the replay buffers, the
episode tracker's running sums, the opponent pool's generator and current snapshot, and the
last logged losses.
"""

from __future__ import annotations

import copy
import json
import os
import signal
import threading
from pathlib import Path
from typing import Any

import torch
from torchrl.collectors import Collector

from gamfq_trl.training.checkpoint import named_keys
from gamfq_trl.training.episode_stats import EpisodeTracker
from gamfq_trl.training.opponent_pool import OpponentPool, SwitchablePolicy


class TrainingInterrupted(Exception):
    """SIGTERM / SIGINT stopped the run after a checkpoint was saved (``signum`` says which)."""

    def __init__(self, message: str, signum: int) -> None:
        super().__init__(message)
        self.signum = signum


def capture_run_state(
    collector: Collector,
    world_env: Any,
    buffers: dict[str, Any],
    tracker: EpisodeTracker,
    pool: OpponentPool | None,
    acting: dict[str, SwitchablePolicy],
    loop: dict[str, Any],
    with_buffers: bool = True,
) -> dict[str, Any]:
    """The run state at a batch boundary (``loop``: the loop's own variables to carry)."""
    state: dict[str, Any] = {
        "carrier": collector._carrier.clone(),
        "collector": {"frames": collector._frames, "iter": collector._iter},
        "worlds": world_env.get_world_state(),
        "tracker": copy.deepcopy(vars(tracker)),
        "acting": {
            g: {"use_snapshot": p.use_snapshot, "frozen": p.frozen.state_dict()}
            for g, p in acting.items()
        },
        "loop": copy.deepcopy(loop),
        "buffers": None,
    }
    if with_buffers:
        state["buffers"] = {g: compact_buffer_state(b.state_dict()) for g, b in buffers.items()}
    if pool is not None:
        state["pool"] = {"rng": pool.rng.getstate(), "opponent": pool.opponent}
    return state


def restore_run_state(
    state: dict[str, Any],
    collector: Collector,
    world_env: Any,
    buffers: dict[str, Any],
    tracker: EpisodeTracker,
    pool: OpponentPool | None,
    acting: dict[str, SwitchablePolicy],
) -> dict[str, Any]:
    """Put :func:`capture_run_state`'s output back; returns its ``loop`` variables."""
    world_env.set_world_state(state["worlds"])
    carrier = state["carrier"]
    if collector._carrier_has_no_device:
        carrier.clear_device_()
    collector._carrier = carrier
    collector._frames = state["collector"]["frames"]
    collector._iter = state["collector"]["iter"]
    vars(tracker).update(copy.deepcopy(state["tracker"]))
    for g, p in acting.items():
        # resumed without a pool (train.opponent_pool=0, no pool_from): nothing would ever
        # switch a saved snapshot opponent back to the live policy
        p.use_snapshot = state["acting"][g]["use_snapshot"] and pool is not None
        p.frozen.load_state_dict(named_keys(state["acting"][g]["frozen"], p.frozen.state_dict()))
    if state["buffers"] is not None:
        for g, b in buffers.items():  # checkpoints load on the CPU: back to the storage device
            sd = expand_buffer_state(state["buffers"][g])
            b.load_state_dict(_to_device(sd, b.storage.device))
    if pool is not None and "pool" in state:
        pool.rng.setstate(state["pool"]["rng"])
        pool.opponent = state["pool"]["opponent"]
    return state["loop"]


def compact_buffer_state(state: dict[str, Any]) -> dict[str, Any]:
    """A replay buffer's state dict with only its filled rows.

    ``LazyTensorStorage`` allocates its whole capacity at the first write and its state dict
    holds all of it, so a run saved after a few episodes wrote ~300 MB of zeros (and filled a
    CI disk). The rows past ``_len`` are never sampled, so dropping them changes nothing;
    :func:`expand_buffer_state` puts zero rows back before loading. The slices are cloned
    because ``torch.save`` of a view writes the view's whole underlying storage."""
    storage = state.get("_storage", {})
    rows, length = storage.get("_storage"), storage.get("_len", 0)
    if not isinstance(rows, dict) or not rows:
        return state
    for key, value in rows.items():
        if isinstance(value, torch.Tensor) and value.shape[:1] != (length,):
            rows[key] = value[:length].clone()
    return state


def expand_buffer_state(state: dict[str, Any]) -> dict[str, Any]:
    """Undo :func:`compact_buffer_state`: pad every storage column with zero rows back to the
    capacity its TensorDict metadata records (full-size state dicts pass unchanged)."""
    rows = state.get("_storage", {}).get("_storage")
    metadata = getattr(rows, "_metadata", None)
    if not isinstance(rows, dict) or not metadata or "" not in metadata:
        return state
    capacity = int(metadata[""]["batch_size"][0])
    for key, value in rows.items():
        if isinstance(value, torch.Tensor) and value.shape[0] < capacity:
            pad = value.new_zeros((capacity - value.shape[0], *value.shape[1:]))
            rows[key] = torch.cat([value, pad])
    return state


def _to_device(obj: Any, device: Any) -> Any:
    """Move the tensors of a nested state dict to ``device``, in place (a TensorDict state
    dict keeps its batch size as an attribute of the dict, so the dicts are not rebuilt)."""
    if isinstance(obj, torch.Tensor):
        return obj.to(device)
    if isinstance(obj, dict):
        for k, v in obj.items():
            obj[k] = _to_device(v, device)
    return obj


def trim_logs(run_dir: str | Path, episode: int) -> None:
    """Drop the rows after ``episode`` from ``episodes.jsonl`` and the CSV logger's scalars
    (a resumed run logs them again); each file is rewritten atomically."""
    run_dir = Path(run_dir)
    history = run_dir / "episodes.jsonl"
    if history.is_file():
        _rewrite(history, lambda line: int(json.loads(line)["episode"]) <= episode)
    for csv in run_dir.glob("logs/*/scalars/**/*.csv"):
        _rewrite(csv, lambda line: int(float(line.split(",", 1)[0])) <= episode)


def _rewrite(path: Path, keep) -> None:
    with open(path) as f:
        lines = f.readlines()
    kept = []
    for line in lines:
        if not line.strip():
            continue
        try:
            ok = keep(line)
        except (ValueError, KeyError, json.JSONDecodeError):
            ok = False  # a line cut by a kill mid-write
        if not ok:
            break  # rows are in episode order: everything after belongs to the lost tail
        kept.append(line if line.endswith("\n") else line + "\n")
    if len(kept) == len(lines):
        return
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as f:
        f.writelines(kept)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


class StopSignals:
    """While installed, SIGTERM and SIGINT only set :attr:`signum` (the loop saves a checkpoint
    at its next batch boundary and stops); a second signal stops at once
    (``KeyboardInterrupt``). Outside the main thread it does nothing."""

    SIGNALS = (signal.SIGTERM, signal.SIGINT)

    def __init__(self) -> None:
        self.signum: int | None = None
        self._previous: dict[int, Any] = {}

    def _handle(self, signum: int, frame: Any) -> None:
        if self.signum is not None:
            raise KeyboardInterrupt(f"second {signal.Signals(signum).name}")
        self.signum = signum

    @property
    def name(self) -> str:
        """The received signal's name (``""`` while none was)."""
        return signal.Signals(self.signum).name if self.signum is not None else ""

    def install(self) -> StopSignals:
        """Catch the signals (until :meth:`restore`); returns ``self``."""
        if threading.current_thread() is threading.main_thread():
            self._previous = {s: signal.signal(s, self._handle) for s in self.SIGNALS}
        return self

    def restore(self) -> None:
        """Put the previous handlers back."""
        for s, handler in self._previous.items():
            signal.signal(s, handler)
        self._previous = {}
