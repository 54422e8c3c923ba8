"""The one builder behind every mean-field Q method: trunk -> mean action -> Q head."""

from __future__ import annotations

from typing import Any

from tensordict.nn import TensorDictModuleBase, TensorDictSequential

from gamfq_trl.algorithms.base import (
    GroupAgent,
    QAlgorithmConfig,
    build_trunk,
    finish_agent,
    group_advantage_learning,
    group_discount,
    make_selector,
    prev_action_keys,
    resolve_reward_scale,
)
from gamfq_trl.modules import QHead
from gamfq_trl.objectives import MeanFieldDQNLoss


def build_q_agent(
    env: Any,
    group: str,
    cfg: QAlgorithmConfig,
    mean_action_modules: dict[str, TensorDictModuleBase],
    *,
    use_mean_action: bool = True,
    stats_keys: dict[str, Any] | None = None,
    loss_options: dict[str, Any] | None = None,
) -> GroupAgent:
    """Compose ``trunk + mean_action_modules + QHead`` with a :class:`MeanFieldDQNLoss`
    (``loss_options``: extra keyword arguments of the loss, e.g. GAMFQ's gate terms).

    The modules are named (``encoder``, ``lstm``, the ``mean_action_modules`` keys,
    ``q_head``), so parameter keys read ``q_network_params.module.gat.module.att_self``; the
    policy is ``{"value_network": ..., "selector": ...}``."""
    trunk, state_key, primers = build_trunk(env, group, cfg)
    for mod in mean_action_modules.values():
        if hasattr(mod, "make_primer"):
            primers.append(mod.make_primer(env.n_agents[group]))
    head = QHead(
        cfg.hidden,
        env.n_actions[group],
        cfg.hidden,
        group=group,
        state_key=state_key,
        mean_action=use_mean_action,
        dueling=cfg.dueling,
    )
    value_network = TensorDictSequential({**trunk, **mean_action_modules, "q_head": head})
    selector = make_selector(group, cfg)
    policy = TensorDictSequential({"value_network": value_network, "selector": selector})
    loss = MeanFieldDQNLoss(
        value_network,
        gamma=group_discount(cfg, group),
        loss_function=cfg.loss_function,
        target=cfg.target,
        selector=selector,
        reward_scale=resolve_reward_scale(env, cfg, group),
        advantage_learning=group_advantage_learning(cfg, group),
        group=group,
        # the online pass on s' takes the target's draw of a~' (MeanFieldDQNLoss): the same
        # loss, cheaper, where the mean action is a parameter-free function of the
        # transition (MFQ); the algorithms with stochastic gates have an option for it
        **{
            "share_next_mean_action": getattr(cfg, "share_next_mean_action", True),
            **(loss_options or {}),
        },
    )
    agent = GroupAgent(
        group=group,
        policy=policy,
        value_network=value_network,
        selector=selector,
        loss=loss,
        primers=primers,
        grad_clip=cfg.grad_clip,
        stats_keys=stats_keys or {},
    )
    return finish_agent(agent, cfg.lr, cfg.tau)


__all__ = ["build_q_agent", "prev_action_keys"]
