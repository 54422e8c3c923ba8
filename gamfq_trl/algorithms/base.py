"""Shared pieces of the algorithms: a config dataclass, the per-group agent, and the
recurrent Q-network trunk every mean-field Q method shares (so the methods differ only in how
they form the mean action)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import torch
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from torch import nn
from torchrl.objectives import LossModule

from gamfq_trl.modules import (
    BoltzmannActionSelector,
    MultiAgentLSTM,
    ObservationEncoder,
)


@dataclass
class QAlgorithmConfig:
    """Hyper-parameters shared by the mean-field Q methods (paper Table 1, NOTES §4).

    Attributes:
        hidden: encoder, LSTM and Q-head width.
        recurrent: use the LSTM trunk (paper Eq. 10); ``False`` feeds the encoding directly.
        view_grid: also encode the MAgent2 view grid (needs the env's ``view_grid=True``).
            Off here so that agents build on any env; the training config (``conf/config.yaml``)
            turns it on, with the env's.
        view_encoder: ``mlp`` (the flattened grid, cell-exact) or ``conv`` (two stride-2
            convolutions); see :class:`~gamfq_trl.modules.ObservationEncoder`.
        view_hidden: width of the ``mlp`` view encoder's layer (``None``: ``2 * hidden``).
            Its product with the flattened grid (7 x 13 x 13 inputs on battle) is the largest
            of every network pass (docs/benchmarks.md, "the matrix-product floor").
        lr: Adam learning rate.
        lr_end: if set, the learning rate falls linearly from ``lr`` to ``lr_end`` over the
            run's ``train.episodes`` (``None``: constant).
        gamma: discount.
        group_gamma: per-group discounts that replace ``gamma`` for the groups named
            (``algo.group_gamma={prey:0.5}``: a short-sighted prey); empty (default): every
            group uses ``gamma``.
        tau: soft target-update rate, applied after every mini-batch.
        loss_function: ``smooth_l1`` (Huber), ``l2`` or ``l1``.
        target: ``boltzmann`` (Eq. 17), ``double`` or ``max``.
        temperature_start, temperature_end: Boltzmann exploration schedule (Eq. 18, read as a
            decaying temperature relative to the spread of Q; see
            ``gamfq_trl.modules.exploration``).
        epsilon_start, epsilon_end: epsilon-uniform mixing schedule.
        group_epsilon_end: per-group values that replace ``epsilon_end`` for the groups
            named (``+algo.group_epsilon_end.prey=0.3``: prey that keep trying every move);
            empty (default): every group decays to ``epsilon_end``. MFAC's actor samples
            from its own softmax and uses neither.
        dueling: a dueling Q head (state value plus mean-centred advantages; see
            :class:`~gamfq_trl.modules.QHead`); off (default): one output per action.
        advantage_learning: the action-gap coefficient ``alpha`` in ``[0, 1)`` of the TD
            target (Bellemare et al. 2016; :class:`~gamfq_trl.objectives.MeanFieldDQNLoss`):
            every non-greedy action's gap to the greedy one grows by ``1 / (1 - alpha)``;
            0 (default): the plain target. Q-learning methods only (MFAC rejects it).
        group_advantage_learning: per-group values that replace ``advantage_learning`` for
            the groups named (``+algo.group_advantage_learning.prey=0.9``); empty (default):
            every group uses ``advantage_learning``.
        grad_clip: max gradient norm.
        reward_scale: rewards are multiplied by this in the TD target; ``None`` (default):
            one over the largest event reward the group can receive (the kill reward on
            battle, food on battle_gathering; on predator_prey a prey kill for the predators,
            being hit for the prey), so the largest reward is 1 (NOTES
            §7 found scaled rewards with a Huber loss the most robust). See
            :func:`resolve_reward_scale`.
    """

    hidden: int = 64
    recurrent: bool = False
    view_grid: bool = False
    view_encoder: str = "mlp"
    view_hidden: int | None = None
    lr: float = 5e-4
    lr_end: float | None = None
    gamma: float = 0.95
    group_gamma: dict[str, float] = field(default_factory=dict)
    tau: float = 0.005
    loss_function: str = "smooth_l1"
    target: str = "double"
    temperature_start: float = 0.0
    temperature_end: float = 0.0
    epsilon_start: float = 1.0
    epsilon_end: float = 0.05
    group_epsilon_end: dict[str, float] = field(default_factory=dict)
    dueling: bool = False
    advantage_learning: float = 0.0
    group_advantage_learning: dict[str, float] = field(default_factory=dict)
    grad_clip: float = 10.0
    reward_scale: float | None = None

    def __post_init__(self) -> None:
        """Reject values that cannot work, with a one-line message naming the option."""
        _check(self.hidden > 0, "hidden", self.hidden, "an integer > 0")
        _check(math.isfinite(self.lr) and self.lr > 0, "lr", self.lr, "a finite number > 0")
        if self.lr_end is not None:
            _check(
                math.isfinite(self.lr_end) and 0 < self.lr_end <= self.lr,
                "lr_end",
                self.lr_end,
                "a number in (0, algo.lr] or null",
            )
        _check(0.0 <= self.gamma <= 1.0, "gamma", self.gamma, "in [0, 1]")
        for group, value in (self.group_gamma or {}).items():
            _check(0.0 <= value <= 1.0, f"group_gamma.{group}", value, "in [0, 1]")
        _check(0.0 < self.tau <= 1.0, "tau", self.tau, "in (0, 1]")
        _check(
            self.loss_function in ("smooth_l1", "l2", "l1"),
            "loss_function",
            self.loss_function,
            "smooth_l1, l2 or l1",
        )
        _check(
            self.target in ("boltzmann", "double", "max"),
            "target",
            self.target,
            "boltzmann, double or max",
        )
        _check(
            self.view_encoder in ("mlp", "conv"), "view_encoder", self.view_encoder, "mlp or conv"
        )
        _check(
            self.view_hidden is None or self.view_hidden > 0,
            "view_hidden",
            self.view_hidden,
            "null (2 x algo.hidden) or an integer > 0",
        )
        for name in ("temperature_start", "temperature_end"):
            val = getattr(self, name)
            _check(math.isfinite(val) and val >= 0, name, val, "a finite number >= 0")
        for name in ("epsilon_start", "epsilon_end"):
            val = getattr(self, name)
            _check(0.0 <= val <= 1.0, name, val, "in [0, 1]")
        for group, value in (self.group_epsilon_end or {}).items():
            _check(0.0 <= value <= 1.0, f"group_epsilon_end.{group}", value, "in [0, 1]")
        gaps = {"advantage_learning": self.advantage_learning}
        gaps.update(
            {f"group_advantage_learning.{g}": v for g, v in self.group_advantage_learning.items()}
        )
        for name, value in gaps.items():
            _check(0.0 <= value < 1.0, name, value, "in [0, 1)")
        _check(
            math.isfinite(self.grad_clip) and self.grad_clip > 0,
            "grad_clip",
            self.grad_clip,
            "a finite number > 0",
        )
        _check(
            self.reward_scale is None
            or (math.isfinite(self.reward_scale) and self.reward_scale > 0),
            "reward_scale",
            self.reward_scale,
            "null (auto) or a finite number > 0",
        )


def per_group(cfg: QAlgorithmConfig, name: str, group: str) -> float:
    """``group``'s value of the option ``name`` (``gamma``, ``epsilon_end``,
    ``advantage_learning``): its entry in ``cfg.group_<name>``, else ``cfg.<name>``."""
    return float((getattr(cfg, f"group_{name}") or {}).get(group, getattr(cfg, name)))


def group_discount(cfg: QAlgorithmConfig, group: str) -> float:
    """``group``'s discount: its entry in ``cfg.group_gamma``, else ``cfg.gamma``."""
    return per_group(cfg, "gamma", group)


def group_advantage_learning(cfg: QAlgorithmConfig, group: str) -> float:
    """``group``'s action-gap coefficient: its entry in ``cfg.group_advantage_learning``,
    else ``cfg.advantage_learning``."""
    return per_group(cfg, "advantage_learning", group)


def resolve_reward_scale(env: Any, cfg: QAlgorithmConfig, group: str | None = None) -> float:
    """``cfg.reward_scale``, or for ``None`` one over the largest event reward of ``env``'s
    task that ``group`` can receive (``env.task.group_reward_scale(group)``; the task's
    :attr:`reward_scale` without a group; 1.0 for an env without a task definition)."""
    if cfg.reward_scale is not None:
        return float(cfg.reward_scale)
    task = getattr(env, "task", None)
    if task is None:
        return 1.0
    if group is not None and hasattr(task, "group_reward_scale"):
        return 1.0 / float(task.group_reward_scale(group))
    return 1.0 / float(task.reward_scale)


def _check(ok: bool, name: str, value: Any, allowed: str) -> None:
    if not ok:
        raise ValueError(f"algo.{name}={value!r} is not allowed; it must be {allowed}")


@dataclass
class GroupAgent:
    """Everything that acts and learns for one group.

    Attributes:
        group: group name (``"red"`` ...).
        policy: acting policy (value network + action selection), a TensorDictSequential.
        value_network: the network the loss re-runs (writes ``(group, "action_value")``).
        selector: the exploration module; annealed with :meth:`set_progress`.
        loss: the group's LossModule.
        primers: env transforms resetting carried state (LSTM, Dirichlet counts).
        optimizer: Adam over the loss's trainable parameters.
        target_updater: ``SoftUpdate`` or ``None``.
        stats_keys: tensordict keys worth logging (e.g. the attention gate).
        on_policy: train on each fresh batch instead of replay samples (MFAC).
        n_step: on-policy agents: the length of the returns cut from the fresh batch for the
            loss's targets (:func:`~gamfq_trl.training.nstep.n_step_transitions`; 1: one-step
            TD). Replay agents use ``train.n_step`` instead.
        shared_with: the group whose networks this group plays and learns with
            (``train.shared_network=true``), else ``None``.
    """

    group: str
    policy: TensorDictSequential
    value_network: TensorDictModuleBase
    selector: BoltzmannActionSelector
    loss: LossModule
    primers: list[Any] = field(default_factory=list)
    optimizer: torch.optim.Optimizer | None = None
    target_updater: Any = None
    grad_clip: float = 10.0
    stats_keys: dict[str, Any] = field(default_factory=dict)
    on_policy: bool = False
    n_step: int = 1
    shared_with: str | None = None

    def set_progress(self, fraction: float) -> None:
        """Anneal exploration (a Q loss built with ``selector=`` follows its temperature) and
        whatever the loss schedules itself (MFAC's entropy weight)."""
        self.selector.set_progress(fraction)
        loss_progress = getattr(self.loss, "set_progress", None)
        if callable(loss_progress):
            loss_progress(fraction)

    def modules(self) -> nn.ModuleDict:
        """The stateful parts, for checkpoints."""
        return nn.ModuleDict({"loss": self.loss})


def build_trunk(
    env: Any, group: str, cfg: QAlgorithmConfig
) -> tuple[dict[str, TensorDictModuleBase], tuple[str, str], list[Any]]:
    """Encoder (+ LSTM): returns the modules by name (``encoder``, ``lstm``: the names their
    parameters carry in checkpoints), the state key the heads read, and primers."""
    view_shape = None
    if cfg.view_grid:
        view_spec = env.observation_spec.get((group, "view"), None)
        if view_spec is None:
            raise ValueError("algo.view_grid=true needs the env built with env.view_grid=true")
        view_shape = tuple(view_spec.shape[-3:])  # C, H, W
    modules: dict[str, TensorDictModuleBase] = {
        "encoder": ObservationEncoder(
            env.obs_dim[group],
            cfg.hidden,
            group=group,
            view_shape=view_shape,
            view_encoder=cfg.view_encoder,
            view_hidden=cfg.view_hidden,
        )
    }
    primers: list[Any] = []
    if cfg.recurrent:
        lstm = MultiAgentLSTM(cfg.hidden, cfg.hidden, group=group, n_agents=env.n_agents[group])
        modules["lstm"] = lstm
        primers.append(lstm.make_tensordict_primer())
    return modules, trunk_state_key(group, cfg), primers


def trunk_state_key(group: str, cfg: QAlgorithmConfig) -> tuple[str, str]:
    """The key of the agent state the trunk writes: the LSTM's ``hidden`` or, without the
    LSTM, the encoder's ``embedding``."""
    return (group, "hidden") if cfg.recurrent else (group, "embedding")


def make_selector(group: str, cfg: QAlgorithmConfig) -> BoltzmannActionSelector:
    """The Boltzmann exploration module configured from ``cfg``."""
    return BoltzmannActionSelector(
        group=group,
        temperature_start=cfg.temperature_start,
        temperature_end=cfg.temperature_end,
        epsilon_start=cfg.epsilon_start,
        epsilon_end=per_group(cfg, "epsilon_end", group),
    )


def finish_agent(agent: GroupAgent, lr: float, tau: float) -> GroupAgent:
    """Attach the optimizer and the soft target updater."""
    from torchrl.objectives import SoftUpdate

    agent.optimizer = torch.optim.Adam(agent.loss.parameters(), lr=lr)
    if getattr(agent.loss, "delay_value", False):
        agent.target_updater = SoftUpdate(agent.loss, tau=tau)
    return agent


def prev_action_keys(env: Any, group: str) -> list[tuple[str, str]]:
    """The previous-action keys ``neighbor_index`` points into for the env's neighbourhood."""
    if getattr(env, "neighborhood", "team") == "all":
        return [(g, "prev_action") for g in env.group_names]
    return [(group, "prev_action")]
