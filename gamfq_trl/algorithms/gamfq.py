"""GAMFQ (the paper): the mean action of the neighbours a learned hard attention keeps.

Trunk (Eq. 10) -> message (Eq. 11) -> GAT scheduler (Eq. 13-14) -> Gumbel hard attention
-> gated mean action (Eq. 15) -> Q head (Eq. 16), trained end to end by the TD error.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from gamfq_trl.algorithms.base import (
    GroupAgent,
    QAlgorithmConfig,
    prev_action_keys,
    trunk_state_key,
)
from gamfq_trl.algorithms.mean_field_q import build_q_agent
from gamfq_trl.modules import GATScheduler, HardAttention, MeanActionAggregator, MessageEncoder


@dataclass
class GAMFQConfig(QAlgorithmConfig):
    """GAMFQ settings on top of :class:`QAlgorithmConfig`.

    Attributes:
        gat_hidden: GAT width (64 in the paper).
        gat_heads: attention heads (4 in the authors' code).
        gumbel_tau: Gumbel-softmax temperature of the hard attention.
    """

    gat_hidden: int = 64
    gat_heads: int = 4
    gumbel_tau: float = 1.0

    def __post_init__(self) -> None:
        """Check the shared options, then the GAT's."""
        super().__post_init__()
        if self.gumbel_tau <= 0 or self.gat_hidden <= 0 or self.gat_heads <= 0:
            raise ValueError(
                f"algo.gumbel_tau={self.gumbel_tau}, algo.gat_hidden={self.gat_hidden} and "
                f"algo.gat_heads={self.gat_heads} must all be > 0"
            )
        if self.gat_hidden % self.gat_heads:
            raise ValueError(
                f"algo.gat_hidden={self.gat_hidden} must be divisible by "
                f"algo.gat_heads={self.gat_heads}"
            )


def build(env: Any, group: str, cfg: GAMFQConfig) -> GroupAgent:
    """Build the GAMFQ agent of ``group``."""
    if getattr(env, "neighborhood", "team") != "team":
        raise ValueError(
            "algo=gamfq passes messages between teammates: it needs env.neighborhood=team, "
            f"got {env.neighborhood!r}"
        )
    modules = [
        MessageEncoder(
            cfg.hidden, cfg.gat_hidden, group=group, in_keys=[trunk_state_key(group, cfg)]
        ),
        GATScheduler(cfg.gat_hidden, cfg.gat_hidden, cfg.gat_heads, group=group),
        HardAttention(cfg.gat_hidden, cfg.gat_hidden, tau=cfg.gumbel_tau, group=group),
        MeanActionAggregator(
            group=group, prev_action_keys=prev_action_keys(env, group), gate_key=(group, "gate")
        ),
    ]
    return build_q_agent(env, group, cfg, modules, stats_keys={"keep_fraction": (group, "gate")})


CONFIG = GAMFQConfig
