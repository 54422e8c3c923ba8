"""GAMFQ ablation: the learned hard attention replaced by a Bernoulli(p) gate per neighbour.

The authors' published code never trained its attention (zero-initialised, rebuilt every
step), so its Gumbel gate kept each neighbour with probability 0.5 regardless of features.
This is that behaviour, as a comparison for the trained attention.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from gamfq_trl.algorithms.base import GroupAgent, QAlgorithmConfig, prev_action_keys
from gamfq_trl.algorithms.mean_field_q import build_q_agent
from gamfq_trl.modules import MeanActionAggregator, RandomGate


@dataclass
class RandomGateConfig(QAlgorithmConfig):
    """Attributes:
    keep_probability: probability of keeping each neighbour (0.5: the authors' code).
    share_next_mean_action: as in :class:`~gamfq_trl.algorithms.gamfq.GAMFQConfig`.
    """

    keep_probability: float = 0.5
    share_next_mean_action: bool = False


def build(env: Any, group: str, cfg: RandomGateConfig) -> GroupAgent:
    """Build the random-gate GAMFQ agent of ``group``."""
    modules = {
        "gate": RandomGate(cfg.keep_probability, group=group),
        "mean_action": MeanActionAggregator(
            group=group, prev_action_keys=prev_action_keys(env, group), gate_key=(group, "gate")
        ),
    }
    return build_q_agent(env, group, cfg, modules, stats_keys={"keep_fraction": (group, "gate")})


CONFIG = RandomGateConfig
