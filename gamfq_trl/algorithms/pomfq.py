"""POMFQ(FOR) (Subramanian et al. 2021, paper Eq. 6): the mean action is the average of U
samples from a per-agent Dirichlet whose counts accumulate the neighbours' actions over the
episode. Samples come from the run's seeded generator (the reference code's fixed sampler seed
made it deterministic).

The loss reuses the mean action where the algorithm has one (``algo.resample_mean_action``,
:class:`POMFQConfig`): drawing U Dirichlet samples per agent is most of POMFQ's cost.
"""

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
    resample_mean_action: ``False`` (default): the TD loss reads the mean action each agent
        acted with, stored in the replay entry, for ``Q(s, a, a~)`` (the transition
        ``(s, a, r, s', a~)`` of the paper's algorithm, what the MFQ / POMFQ reference code
        stores), and its two passes on ``s'`` (target, and online for the Boltzmann / double
        target) share one fresh draw of ``a~'``: one set of ``U`` Dirichlet samples per
        mini-batch instead of three, the same estimator of Eq. 6 (``MeanFieldDQNLoss``
        ``reuse_mean_action=True``). ``True``: the earlier behaviour, every pass re-runs the
        whole network and draws its own samples (the online ``a~`` is then a new draw, not
        the one acted with, and the two ``a~'`` differ).
    """

    dirichlet_samples: int = 100
    dirichlet_prior: float = 1.0
    resample_mean_action: bool = False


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
    return build_q_agent(
        env,
        group,
        cfg,
        {"mean_action": dirichlet},
        loss_options={
            "reuse_mean_action": not cfg.resample_mean_action,
            "share_next_mean_action": not cfg.resample_mean_action,
        },
    )


CONFIG = POMFQConfig
