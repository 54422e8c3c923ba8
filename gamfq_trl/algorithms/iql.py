"""Independent Q-learning: the same recurrent Q network and loss, with no mean action."""

from __future__ import annotations

from typing import Any

from gamfq_trl.algorithms.base import GroupAgent, QAlgorithmConfig
from gamfq_trl.algorithms.mean_field_q import build_q_agent


def build(env: Any, group: str, cfg: QAlgorithmConfig) -> GroupAgent:
    """Build the IQL agent of ``group``."""
    return build_q_agent(env, group, cfg, {}, use_mean_action=False)


CONFIG = QAlgorithmConfig
