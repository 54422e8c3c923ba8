"""Loggers: wandb in offline mode by default (no account, no network), CSV, or none."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

BACKENDS = ("wandb", "csv", "none")


def make_logger(cfg: DictConfig, run_dir: Path) -> Any:
    """A torchrl logger for ``cfg.logger.backend`` writing under ``run_dir``; ``None`` for
    ``none``."""
    backend = cfg.logger.backend
    if backend not in BACKENDS:
        raise ValueError(f"logger.backend={backend!r} is not one of {BACKENDS}")
    name = f"{cfg.algo.name}_{cfg.env.task}_s{cfg.seed}"
    if backend == "none":
        return None
    if backend == "csv":
        from torchrl.record.loggers.csv import CSVLogger

        return CSVLogger(exp_name=name, log_dir=str(run_dir / "logs"))
    from torchrl.record.loggers.wandb import WandbLogger

    mode = cfg.logger.get("mode", "offline")
    if mode not in ("offline", "online", "disabled"):
        raise ValueError(f"logger.mode={mode!r} must be offline, online or disabled")
    os.environ.setdefault("WANDB_SILENT", "true")
    return WandbLogger(
        exp_name=name,
        offline=mode != "online",
        save_dir=str(run_dir),
        project=cfg.logger.get("project", "gamfq_trl"),
        mode=mode,
        config=OmegaConf.to_container(cfg, resolve=True),
        log_env_packages=False,
    )
