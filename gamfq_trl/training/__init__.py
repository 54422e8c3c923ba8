"""Training: the self-play loop (:func:`train`), checkpoints and logging."""

from __future__ import annotations

from gamfq_trl.training.checkpoint import load_agents, read_checkpoint, save_checkpoint
from gamfq_trl.training.train import train

__all__ = ["load_agents", "read_checkpoint", "save_checkpoint", "train"]
