"""GAMFQ (the paper): the mean action of the neighbours a learned hard attention keeps.

Trunk (Eq. 10) -> message (Eq. 11) -> GAT scheduler (Eq. 13-14) -> hard attention
-> gated mean action (Eq. 15) -> Q head (Eq. 16), trained end to end by the TD error.

How the hard attention is trained is ``algo.gate`` (:data:`GATES`, README "GAMFQ's gate"):

* ``paper``: the paper's straight-through Gumbel-softmax on the GAT features
  ``MLP(LN(e_j || e_i))``. It keeps neighbours whose actions are pure noise (0.5 -> 0.76-1.00
  on the control task): the straight-through gradient of the normalised mean is biased
  towards "keep" (``tests/test_gate_selection.py``, issue 11). GAT features ``e_i`` of
  neighbours that share a neighbourhood are also similar mixtures, which makes them hard to
  tell apart; the other gates add each agent's own message ``m_i`` to the pair features.
* the others read the pair features ``(e_j || m_j) || (e_i || m_i)`` (GAT feature and own
  message), and differ in the estimator and in a KL budget ``KL(Bernoulli(pi) ||
  Bernoulli(p))`` on the keep probability: ``straight_through``, ``budget``
  (straight-through + budget), ``score`` (REINFORCE on the agent's TD error) and
  ``score_budget`` (REINFORCE + budget, the default: the only one that keeps the informative
  neighbours, drops the noise ones, and drops neighbours whose actions are all noise).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey

from gamfq_trl.algorithms.base import (
    GroupAgent,
    QAlgorithmConfig,
    prev_action_keys,
    trunk_state_key,
)
from gamfq_trl.algorithms.mean_field_q import build_q_agent
from gamfq_trl.modules import GATScheduler, HardAttention, MeanActionAggregator, MessageEncoder


class Gate(NamedTuple):
    """How one ``algo.gate`` option trains the hard attention.

    Attributes:
        estimator: ``HardAttention`` estimator (``straight_through`` or ``score_function``).
        own_message: the pair features also hold each agent's own message.
        budget: add the KL budget term to the loss.
    """

    estimator: str
    own_message: bool
    budget: bool


GATES: dict[str, Gate] = {
    "paper": Gate("straight_through", own_message=False, budget=False),
    "straight_through": Gate("straight_through", own_message=True, budget=False),
    "budget": Gate("straight_through", own_message=True, budget=True),
    "score": Gate("score_function", own_message=True, budget=False),
    "score_budget": Gate("score_function", own_message=True, budget=True),
}
"""The ``algo.gate`` options (README "GAMFQ's gate" has their measured keep-fractions)."""


@dataclass
class GAMFQConfig(QAlgorithmConfig):
    """GAMFQ settings on top of :class:`QAlgorithmConfig`.

    Attributes:
        gat_hidden: GAT width (64 in the paper).
        gat_heads: attention heads (4 in the authors' code).
        gumbel_tau: Gumbel-softmax temperature of the straight-through gates (it only scales
            their gradient).
        gate: how the hard attention is trained, one of :data:`GATES`.
        gate_budget: the budget's keep probability ``p``.
        gate_budget_coef: weight of the budget's KL term.
        gate_score_coef: weight of the score-function term.
        gate_warmup: the gate's own loss terms carry no gradient until this fraction of
            ``train.exploration_episodes`` has passed (0: from the first update; 1: once
            exploration has decayed). See ``MeanFieldDQNLoss``.
        share_next_mean_action: the loss's online pass on ``s'`` (which only ranks the next
            actions for the Boltzmann / double target) takes the target pass's draw of the
            gated mean action and skips the attention there (~8% of the update); ``False``
            (default): it draws its own gates. Measured on battle (seeds 0 and 1, 400
            episodes), ``True`` learned slower and ended weaker against ``scripted``
            (docs/learning.md "One draw of the next mean action"). See ``MeanFieldDQNLoss``.
    """

    gat_hidden: int = 64
    gat_heads: int = 4
    gumbel_tau: float = 1.0
    gate: str = "score_budget"
    gate_budget: float = 0.1
    gate_budget_coef: float = 0.1
    gate_score_coef: float = 1.0
    gate_warmup: float = 0.0
    share_next_mean_action: bool = False

    def __post_init__(self) -> None:
        """Check the shared options, then the GAT's and the gate's."""
        super().__post_init__()
        if self.gate not in GATES:
            raise ValueError(f"unknown algo.gate {self.gate!r}; allowed: {', '.join(GATES)}")
        if not 0.0 < self.gate_budget < 1.0:
            raise ValueError(f"algo.gate_budget={self.gate_budget} must be in (0, 1)")
        if not self.gate_warmup >= 0.0:
            raise ValueError(f"algo.gate_warmup={self.gate_warmup} must be >= 0")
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


def gate_modules(
    group: str, cfg: GAMFQConfig, prev_keys: list[NestedKey] | None = None
) -> dict[str, TensorDictModuleBase]:
    """Message -> GAT -> hard attention -> gated mean action, from the trunk's state
    (``(group, "hidden")``, or ``(group, "embedding")`` without the LSTM), by name
    (``message``, ``gat``, ``hard_attention``, ``mean_action``: the names their parameters
    carry in checkpoints; compose them with ``TensorDictSequential({...})``)."""
    gate = GATES[cfg.gate]
    features = [(group, "node_feature")] + ([(group, "message")] if gate.own_message else [])
    return {
        "message": MessageEncoder(
            cfg.hidden,
            cfg.gat_hidden,
            group=group,
            # the gate's own loss terms (score function, budget) train the attention only:
            # measured, they left the shared encoder unable to learn to fight (docs/learning.md)
            detach_input=gate.estimator == "score_function" or gate.budget,
            in_keys=[trunk_state_key(group, cfg)],
        ),
        "gat": GATScheduler(cfg.gat_hidden, cfg.gat_hidden, cfg.gat_heads, group=group),
        "hard_attention": HardAttention(
            cfg.gat_hidden * len(features),
            cfg.gat_hidden,
            tau=cfg.gumbel_tau,
            estimator=gate.estimator,
            group=group,
            feature_keys=features,
        ),
        "mean_action": MeanActionAggregator(
            group=group, prev_action_keys=prev_keys, gate_key=(group, "gate")
        ),
    }


def gate_loss_options(cfg: GAMFQConfig) -> dict[str, float]:
    """The :class:`~gamfq_trl.objectives.MeanFieldDQNLoss` gate options for ``cfg.gate``."""
    gate = GATES[cfg.gate]
    return {
        "gate_prior": cfg.gate_budget,
        "gate_prior_coef": cfg.gate_budget_coef if gate.budget else 0.0,
        "gate_score_coef": cfg.gate_score_coef if gate.estimator == "score_function" else 0.0,
        "gate_warmup": cfg.gate_warmup,
    }


def build(env: Any, group: str, cfg: GAMFQConfig) -> GroupAgent:
    """Build the GAMFQ agent of ``group``."""
    if getattr(env, "neighborhood", "team") != "team":
        raise ValueError(
            "algo=gamfq passes messages between teammates: it needs env.neighborhood=team, "
            f"got {env.neighborhood!r}"
        )
    return build_q_agent(
        env,
        group,
        cfg,
        gate_modules(group, cfg, prev_action_keys(env, group)),
        stats_keys={"keep_fraction": (group, "gate")},
        loss_options=gate_loss_options(cfg),
    )


CONFIG = GAMFQConfig
