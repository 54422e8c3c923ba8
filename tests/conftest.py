"""Shared test setup: one torch thread (the box is small and shared) and a config composer."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
CONF_DIR = ROOT / "conf"


def load_script(name: str) -> ModuleType:
    """Import ``scripts/<name>.py`` as a module (registered in ``sys.modules`` so that its
    dataclasses can find it)."""
    spec = importlib.util.spec_from_file_location(
        f"_script_{name}", ROOT / "scripts" / f"{name}.py"
    )
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


# tiny settings shared by the training tests (a 2-episode run takes about a second)
TINY = [
    "env=battle",
    "env.n_red=4",
    "env.n_blue=4",
    "env.map_size=16",
    "env.max_steps=20",
    "train.episodes=2",
    "train.warmup_steps=10",
    "train.steps_per_batch=10",
    "train.batch_size=4",
    "train.checkpoint_every=1",
    "logger=none",
    # two networks, so per-group behaviour (losses, checkpoints) stays visible; the shared
    # network (the battle default) has its own tests in test_sharing.py
    "train.shared_network=false",
]

# tiny env overrides per task (the TINY list above is battle's)
TINY_ENV = {
    "battle": ["env=battle", "env.n_red=4", "env.n_blue=4"],
    "battle_gathering": ["env=battle_gathering", "env.n_red=4", "env.n_blue=4", "env.n_food=8"],
    "predator_prey": ["env=predator_prey", "env.n_predator=4", "env.n_prey=4"],
}


def tiny(task: str = "battle") -> list[str]:
    """:data:`TINY` with ``task``'s env overrides."""
    return TINY_ENV[task] + [o for o in TINY if not o.startswith("env=") and "n_" not in o]


def pytest_configure(config: pytest.Config) -> None:
    """Limit torch to one CPU thread for the whole session."""
    torch.set_num_threads(1)


@pytest.fixture(autouse=True)
def _one_thread():
    """Tests (or code under test) may change the thread count; put it back to one."""
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(1)


def compose_config(overrides: list[str]):
    """The Hydra config ``scripts/train.py`` would get for ``overrides`` (no Hydra run dir)."""
    from hydra import compose, initialize_config_dir

    from gamfq_trl.training.config import register_configs

    register_configs()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose("config", overrides=overrides)
