"""MFAC: mean-field actor-critic (Yang et al. 2018) with a fixed observation radius.

Actor ``pi(. | s_j, a~_j)`` (softmax at temperature 0.1) and critic ``Q(s_j, ., a~_j)`` share
the recurrent trunk; ``a~_j`` is the mean action of every neighbour within R. Trained on each
fresh batch (on-policy), with no bootstrapping past an agent's death.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from tensordict.nn import TensorDictSequential

from gamfq_trl.algorithms.base import (
    GroupAgent,
    QAlgorithmConfig,
    build_trunk,
    finish_agent,
    group_discount,
    prev_action_keys,
    resolve_reward_scale,
)
from gamfq_trl.modules import ActorHead, BoltzmannActionSelector, MeanActionAggregator, QHead
from gamfq_trl.objectives import MeanFieldActorCriticLoss


@dataclass
class MFACConfig(QAlgorithmConfig):
    """MFAC settings (NOTES §4).

    The defaults since 2026-12-17 (``actor_detach_state=True``, ``n_step=16``,
    ``entropy_coef_end=0.02``) are the first setting here whose MFAC teams learn to fight in
    self-play (3 of 3 seeds on battle; docs/reproduction.md "MFAC"); Yang et al.'s one-step
    form with a shared trunk is ``algo.actor_detach_state=false algo.n_step=1
    algo.entropy_coef_end=null``, which did not learn at this schedule.

    Attributes:
        actor_temperature: softmax temperature of the actor (0.1).
        value_coef: critic loss weight (0.1).
        entropy_coef: entropy bonus weight (0.08); the start value when ``entropy_coef_end``
            is set.
        entropy_coef_end: the entropy weight reached at the end of
            ``train.exploration_episodes``, linearly (``None``: constant ``entropy_coef``).
        actor_detach_state: the actor head reads a detached copy of the trunk's state, so the
            shared encoder is trained by the critic's TD loss alone (the policy gradient and
            entropy terms train the actor's own layers).
        n_step: the critic's target spans this many steps of the fresh (on-policy) batch,
            ``sum_{i<n} gamma^i r_{t+i} + gamma^n V_target(s_{t+n})``, cut at an agent's death,
            the episode's end and the batch's end (1: one-step TD, Yang et al.'s form).
    """

    actor_temperature: float = 0.1
    value_coef: float = 0.1
    entropy_coef: float = 0.08
    entropy_coef_end: float | None = 0.02
    actor_detach_state: bool = True
    n_step: int = 16

    def __post_init__(self) -> None:
        """The shared checks, and no action-gap term: MFAC's critic has no greedy target."""
        super().__post_init__()
        gaps = {g: v for g, v in self.group_advantage_learning.items() if v}
        if self.advantage_learning or gaps:
            value = self.advantage_learning or gaps
            raise ValueError(
                f"algo.advantage_learning={value!r} is not allowed with algo=mfac (its critic "
                "learns the actor's values, not a greedy target); it must be 0"
            )


def build(env: Any, group: str, cfg: MFACConfig) -> GroupAgent:
    """Build the MFAC agent of ``group``."""
    if int(cfg.n_step) < 1:
        raise ValueError(f"algo.n_step={cfg.n_step} is not allowed; it must be >= 1")
    for name in ("entropy_coef", "entropy_coef_end"):
        value = getattr(cfg, name)
        if value is not None and float(value) < 0:
            raise ValueError(f"algo.{name}={value} is not allowed; it must be >= 0")
    trunk, state_key, primers = build_trunk(env, group, cfg)
    n_actions = env.n_actions[group]
    # named modules: parameter keys read ``network_params.module.actor_head.module...``
    network = TensorDictSequential(
        {
            **trunk,
            "mean_action": MeanActionAggregator(
                group=group, prev_action_keys=prev_action_keys(env, group)
            ),
            "actor_head": ActorHead(
                cfg.hidden,
                n_actions,
                cfg.hidden,
                group=group,
                state_key=state_key,
                detach_state=cfg.actor_detach_state,
            ),
            "q_head": QHead(
                cfg.hidden,
                n_actions,
                cfg.hidden,
                group=group,
                state_key=state_key,
                dueling=cfg.dueling,
            ),
        }
    )
    # the actor's own softmax is the exploration: a fixed temperature, no schedule
    selector = BoltzmannActionSelector(
        group=group,
        temperature_start=cfg.actor_temperature,
        temperature_end=cfg.actor_temperature,
        action_value_key=(group, "logits"),
        relative=False,
    )
    loss = MeanFieldActorCriticLoss(
        network,
        gamma=group_discount(cfg, group),
        temperature=cfg.actor_temperature,
        value_coef=cfg.value_coef,
        entropy_coef=cfg.entropy_coef,
        entropy_coef_end=cfg.entropy_coef_end,
        reward_scale=resolve_reward_scale(env, cfg, group),
        loss_function=cfg.loss_function,
        group=group,
    )
    agent = GroupAgent(
        group=group,
        policy=TensorDictSequential({"value_network": network, "selector": selector}),
        value_network=network,
        selector=selector,
        loss=loss,
        primers=primers,
        grad_clip=cfg.grad_clip,
        on_policy=True,
        n_step=cfg.n_step,
    )
    return finish_agent(agent, cfg.lr, cfg.tau)


CONFIG = MFACConfig
