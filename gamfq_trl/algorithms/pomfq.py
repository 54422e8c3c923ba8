"""POMFQ(FOR) (Subramanian et al. 2021, paper Eq. 6): the mean action is the average of U
samples from a per-agent Dirichlet whose counts accumulate the neighbours' actions over the
episode. Samples come from the run's seeded generator (the reference code's fixed sampler seed
made it deterministic)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from gamfq_trl.algorithms.base import GroupAgent, QAlgorithmConfig, prev_action_keys
from gamfq_trl.algorithms.mean_field_q import build_q_agent
from gamfq_trl.modules import DirichletMeanAction


@dataclass
class POMFQConfig(QAlgorithmConfig):
    """Attributes:
    dirichlet_samples: U, samples averaged per mean action (100 in the paper).
    dirichlet_prior: eta, the Dirichlet prior count per action.
    """

    dirichlet_samples: int = 100
    dirichlet_prior: float = 1.0


def build(env: Any, group: str, cfg: POMFQConfig) -> GroupAgent:
    """Build the POMFQ(FOR) agent of ``group``."""
    dirichlet = DirichletMeanAction(
        env.n_actions[group],
        group=group,
        n_samples=cfg.dirichlet_samples,
        prior=cfg.dirichlet_prior,
        prev_action_keys=prev_action_keys(env, group),
        n_agents=env.n_agents[group],
    )
    return build_q_agent(env, group, cfg, {"mean_action": dirichlet})


CONFIG = POMFQConfig
