"""Mean-field actor-critic loss (MFAC, Yang et al. 2018) for one agent group."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModuleBase, dispatch
from tensordict.utils import NestedKey
from torchrl.objectives.utils import distance_loss

from gamfq_trl.objectives.common import GroupLoss


class MeanFieldActorCriticLoss(GroupLoss):
    """Actor-critic with a mean-field critic ``Q(s_j, ., a~_j)`` and an actor
    ``pi(. | s_j, a~_j) = softmax(logits / temperature)``.

    * critic: ``value_coef * (Q(s, a, a~) - y)^2`` (Huber by default) with
      ``y = r + d (1 - terminated) V_target(s')`` and ``V(s) = sum_a pi(a|s) Q(s, a)``, where
      ``d`` is ``("next", group, "discount")`` when the batch holds n-step transitions
      (:func:`~gamfq_trl.training.nstep.n_step_transitions`: ``r`` is then the discounted
      sum of n rewards and ``s'`` the state n steps on), else ``gamma``;
      ``terminated`` is per agent, so nothing bootstraps past an agent's death (the reference
      code did).
    * actor: ``-log pi(a | s, a~) (Q(s, a, a~) - V(s))`` (advantage detached) minus
      ``entropy_coef * H(pi)``.

    Meant for fresh (on-policy) batches. The network must write ``logits`` and
    ``action_value`` under the group.

    Args:
        network: TensorDictModule writing ``(group, "logits")`` and ``(group, "action_value")``.
        gamma: discount.
        temperature: actor softmax temperature (0.1 in the paper).
        value_coef: critic loss weight (0.1).
        entropy_coef: entropy bonus weight (0.08); with ``entropy_coef_end``, its value at
            the start of :meth:`set_progress`'s schedule.
        entropy_coef_end: where the entropy weight ends, linearly over the schedule
            (``None``: constant).
        reward_scale: rewards are multiplied by this.
        group: sets the default keys to ``(group, ...)``.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from tensordict.nn import TensorDictModule
        >>> net = TensorDictModule(torch.nn.Linear(6, 10), [("red", "observation")],
        ...     [("red", "out")])
        >>> split = TensorDictModule(lambda x: (x[..., :5], x[..., 5:]), [("red", "out")],
        ...     [("red", "logits"), ("red", "action_value")])
        >>> from tensordict.nn import TensorDictSequential
        >>> loss = MeanFieldActorCriticLoss(TensorDictSequential(net, split), group="red")
        >>> td = TensorDict({"red": {"observation": torch.randn(4, 3, 6),
        ...     "action": torch.randint(5, (4, 3)), "mask": torch.ones(4, 3, dtype=torch.bool)},
        ...     "next": {"red": {"observation": torch.randn(4, 3, 6),
        ...     "reward": torch.randn(4, 3, 1),
        ...     "terminated": torch.zeros(4, 3, 1, dtype=torch.bool)}}}, [4])
        >>> out = loss(td)
        >>> (out["loss_actor"] + out["loss_critic"] + out["loss_entropy"]).backward()
    """

    @dataclass
    class _AcceptedKeys:
        """Tensordict keys this loss reads; change them with :meth:`set_keys`.

        Attributes:
            logits: ``[*B, n, A]`` actor logits.
            action_value: ``[*B, n, A]`` critic values.
            action: ``[*B, n]`` action taken.
            reward: ``[*B, n, 1]`` under ``"next"``.
            terminated: ``[*B, n, 1]`` under ``"next"``.
            discount: ``[*B, n, 1]`` under ``"next"``, optional (n-step transitions).
            mask: ``[*B, n]`` alive when acting.
        """

        logits: NestedKey = ("agents", "logits")
        action_value: NestedKey = ("agents", "action_value")
        action: NestedKey = ("agents", "action")
        reward: NestedKey = ("agents", "reward")
        terminated: NestedKey = ("agents", "terminated")
        discount: NestedKey = ("agents", "discount")
        mask: NestedKey = ("agents", "mask")

    tensor_keys: _AcceptedKeys
    default_keys = _AcceptedKeys
    network: TensorDictModuleBase
    network_params: TensorDictParams
    target_network_params: TensorDictParams

    def __init__(
        self,
        network: TensorDictModuleBase,
        *,
        gamma: float = 0.95,
        temperature: float = 0.1,
        value_coef: float = 0.1,
        entropy_coef: float = 0.08,
        entropy_coef_end: float | None = None,
        reward_scale: float = 1.0,
        loss_function: str = "smooth_l1",
        group: str | None = None,
    ) -> None:
        super().__init__()
        if temperature <= 0:
            raise ValueError(f"MFAC temperature={temperature} must be > 0")
        self.delay_value = True
        self.convert_to_functional(network, "network", create_target_params=True)
        self.gamma = gamma
        self.temperature = temperature
        self.value_coef = value_coef
        self.entropy_coef = entropy_coef
        self.entropy_schedule = (
            entropy_coef,
            entropy_coef if entropy_coef_end is None else entropy_coef_end,
        )
        self.reward_scale = reward_scale
        self.loss_function = loss_function
        if group is not None:
            self._set_group_keys(group)
        self.loss_mask_key = None

    def set_progress(self, fraction: float) -> None:
        """Anneal the entropy weight: ``fraction`` 0 gives ``entropy_coef``, >= 1
        ``entropy_coef_end``."""
        f = min(max(fraction, 0.0), 1.0)
        start, end = self.entropy_schedule
        self.entropy_coef = start + f * (end - start)

    def _run(self, td: TensorDictBase, params: TensorDictBase) -> tuple[torch.Tensor, torch.Tensor]:
        out = self._run_network(td, params)
        return out.get(self.tensor_keys.logits), out.get(self.tensor_keys.action_value)

    @dispatch
    def forward(self, tensordict: TensorDictBase) -> TensorDict:
        """Return ``loss_actor``, ``loss_critic``, ``loss_entropy`` (sum them), ``entropy`` and
        ``advantage_gap`` (mean ``max_a Q(s, a) - V(s)``, a diagnostic)."""
        logits, q = self._run(tensordict, self.network_params)
        log_pi = torch.log_softmax(logits / self.temperature, dim=-1)
        pi = log_pi.exp()
        action = tensordict.get(self.tensor_keys.action).unsqueeze(-1)
        q_a = q.gather(-1, action)
        with torch.no_grad():
            nxt = tensordict.get("next")
            next_logits, next_q = self._run(nxt, self.target_network_params)
            next_v = (torch.softmax(next_logits / self.temperature, -1) * next_q).sum(
                -1, keepdim=True
            )
            reward = nxt.get(self.tensor_keys.reward) * self.reward_scale
            not_terminal = 1.0 - nxt.get(self.tensor_keys.terminated).to(reward.dtype)
            discount = nxt.get(self.tensor_keys.discount, None)
            discount = self.gamma if discount is None else discount
            target = reward + discount * not_terminal * next_v
            v = (pi * q).sum(-1, keepdim=True)
            advantage = q_a - v
        mask = tensordict.get(self.tensor_keys.mask).unsqueeze(-1)
        denom = mask.sum().clamp_min(1)
        entropy = -(pi * log_pi).sum(-1, keepdim=True)
        critic = distance_loss(q_a, target, self.loss_function)
        actor = -log_pi.gather(-1, action) * advantage
        return TensorDict(
            {
                "loss_actor": (actor * mask).sum() / denom,
                "loss_critic": self.value_coef * (critic * mask).sum() / denom,
                "loss_entropy": -self.entropy_coef * (entropy * mask).sum() / denom,
                "entropy": (entropy.detach() * mask).sum() / denom,
                # how far the critic's best action is above the policy's average: the policy
                # sharpens only where this is large against entropy_coef (pi ~ exp(A / c))
                "advantage_gap": ((q.max(-1, keepdim=True).values - v) * mask).sum().detach()
                / denom,
            },
            [],
        )
