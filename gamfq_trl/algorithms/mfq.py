"""MFQ with a fixed observation radius: the mean action of every neighbour within R
(the partially observable MFQ of the paper's evaluation section)."""

from __future__ import annotations

from typing import Any

from gamfq_trl.algorithms.base import GroupAgent, QAlgorithmConfig, prev_action_keys
from gamfq_trl.algorithms.mean_field_q import build_q_agent
from gamfq_trl.modules import MeanActionAggregator


def build(env: Any, group: str, cfg: QAlgorithmConfig) -> GroupAgent:
    """Build the MFQ agent of ``group``."""
    agg = MeanActionAggregator(group=group, prev_action_keys=prev_action_keys(env, group))
    return build_q_agent(env, group, cfg, {"mean_action": agg})


CONFIG = QAlgorithmConfig
