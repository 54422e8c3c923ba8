"""Training: the self-play loop (:func:`train`), checkpoints and logging."""

from __future__ import annotations

from gamfq_trl.training.checkpoint import load_agents, read_checkpoint, save_checkpoint
from gamfq_trl.training.train import train
from gamfq_trl.training.warm_start import init_from_checkpoint

__all__ = ["init_from_checkpoint", "load_agents", "read_checkpoint", "save_checkpoint", "train"]
