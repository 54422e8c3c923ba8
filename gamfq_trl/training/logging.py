"""Loggers: wandb in offline mode by default (no account, no network), CSV, or none."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf
from torchrl.record.loggers import get_logger

BACKENDS = ("wandb", "csv", "none")


def make_logger(cfg: DictConfig, run_dir: Path) -> Any:
    """torchrl's ``get_logger`` for ``cfg.logger.backend`` writing under ``run_dir``
    (``none``: ``None``), with our defaults: wandb offline unless ``logger.mode=online``,
    silent, without the env-package scan.

    The experiment name is ``<algo>_<task>_s<seed>``, not torchrl's ``generate_exp_name``
    (which appends a uuid and the time): the run directory is already unique, and a resumed
    run keeps its name."""
    backend = cfg.logger.backend
    if backend not in BACKENDS:
        raise ValueError(f"logger.backend={backend!r} is not one of {BACKENDS}")
    name = f"{cfg.algo.name}_{cfg.env.task}_s{cfg.seed}"
    if backend == "none":
        return None
    if backend == "csv":
        return get_logger("csv", str(run_dir / "logs"), name)
    mode = cfg.logger.get("mode", "offline")
    if mode not in ("offline", "online", "disabled"):
        raise ValueError(f"logger.mode={mode!r} must be offline, online or disabled")
    os.environ.setdefault("WANDB_SILENT", "true")
    wandb_kwargs = {
        "offline": mode != "online",
        "project": cfg.logger.get("project", "gamfq_trl"),
        "mode": mode,
        "config": OmegaConf.to_container(cfg, resolve=True),
        "log_env_packages": False,
    }
    return get_logger("wandb", str(run_dir), name, wandb_kwargs=wandb_kwargs)
