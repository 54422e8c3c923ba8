"""Boltzmann action selection over Q values (paper Eq. 18), with a decaying temperature.

Eq. 18 writes ``exp(-beta Q)`` and Table 1 calls beta an exploration rate decaying from 1 to
0; read literally that prefers the worst actions and gets *more* random over training. We read
it as an exploration strength: a softmax over Q whose temperature decays from
``temperature_start`` (near uniform) to ``temperature_end`` (near greedy), optionally mixed
with an epsilon-uniform floor. The training loop anneals both with :meth:`set_progress`.

The temperature is relative to the spread of each agent's Q-values (``Q / (T * std_a Q)``):
with rewards scaled by 1/100, Q differences between actions are ~1e-3, and any absolute
temperature that explores early leaves the policy uniform for most of training (measured:
entropy still 2.93 of the maximum 3.04 after 34 episodes with T decaying to 0.01).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.nn.probabilistic import InteractionType, interaction_type
from tensordict.utils import NestedKey


def boltzmann_probs(
    action_value: torch.Tensor, temperature: float, epsilon: float = 0.0, relative: bool = True
) -> torch.Tensor:
    """``(1 - epsilon) softmax(Q / (T s)) + epsilon / A``; ``T <= 0`` means greedy.

    ``s`` is the standard deviation of Q over actions (per agent) when ``relative``, else 1.
    """
    n = action_value.shape[-1]
    if temperature <= 0:
        probs = torch.nn.functional.one_hot(action_value.argmax(-1), n).to(action_value.dtype)
    else:
        scale = temperature
        if relative:
            scale = temperature * action_value.std(-1, keepdim=True).clamp_min(1e-8)
        probs = torch.softmax(action_value / scale, dim=-1)
    if epsilon > 0:
        probs = (1.0 - epsilon) * probs + epsilon / n
    return probs


class BoltzmannActionSelector(TensorDictModuleBase):
    """Sample ``(group, "action")`` from a Boltzmann policy over ``(group, "action_value")``.

    Greedy (argmax) under ``set_interaction_type("deterministic")``, which evaluation uses.
    Also writes ``(group, "action_entropy")`` ``[*B, n]``, the entropy of the sampling
    distribution (logged to show that exploration really explores). Dead agents (``mask``
    False) get action 0 (ignored by the env).

    Args:
        group: agent group.
        temperature_start, temperature_end: Boltzmann temperature schedule.
        epsilon_start, epsilon_end: epsilon-uniform mixing schedule (0 disables).
        relative: temperature relative to the per-agent std of Q over actions (default);
            ``False`` uses ``softmax(Q / T)``.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> sel = BoltzmannActionSelector(group="red")
        >>> td = TensorDict({"red": {"action_value": torch.randn(2, 5, 21),
        ...     "mask": torch.ones(2, 5, dtype=torch.bool)}}, [2])
        >>> sel(td)["red", "action"].shape
        torch.Size([2, 5])
    """

    def __init__(
        self,
        *,
        group: str = "agents",
        temperature_start: float = 1.0,
        temperature_end: float = 0.05,
        epsilon_start: float = 0.0,
        epsilon_end: float = 0.0,
        relative: bool = True,
        action_value_key: NestedKey | None = None,
        mask_key: NestedKey | None = None,
        action_key: NestedKey | None = None,
    ) -> None:
        super().__init__()
        if temperature_start < 0 or temperature_end < 0:
            raise ValueError(
                f"temperatures must be >= 0, got start={temperature_start} end={temperature_end}"
            )
        for name, eps in (("epsilon_start", epsilon_start), ("epsilon_end", epsilon_end)):
            if not 0.0 <= eps <= 1.0:
                raise ValueError(f"{name}={eps} must be in [0, 1]")
        self.action_value_key = action_value_key or (group, "action_value")
        self.mask_key = mask_key or (group, "mask")
        self.action_key = action_key or (group, "action")
        self.entropy_key = (group, "action_entropy")
        self.in_keys = [self.action_value_key, self.mask_key]
        self.out_keys = [self.action_key, self.entropy_key]
        self.schedule = (temperature_start, temperature_end, epsilon_start, epsilon_end)
        self.temperature = temperature_start
        self.epsilon = epsilon_start
        self.relative = relative

    def set_progress(self, fraction: float) -> None:
        """Anneal linearly: ``fraction`` 0 gives the start values, >= 1 the end values."""
        f = min(max(fraction, 0.0), 1.0)
        t0, t1, e0, e1 = self.schedule
        self.temperature = t0 + f * (t1 - t0)
        self.epsilon = e0 + f * (e1 - e0)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Write the chosen action (Boltzmann / epsilon-greedy over the alive agents' Q
        values; greedy under a deterministic interaction type) into ``tensordict``."""
        q = tensordict.get(self.action_value_key, None)
        mask = tensordict.get(self.mask_key, None)
        if q is None or mask is None:
            key = self.action_value_key if q is None else self.mask_key
            hint = (
                "; wrap PettingZoo envs with PettingZooWrapper(..., use_mask=True) or pass "
                "mask_key="
                if q is not None
                else ""
            )
            raise ValueError(f"BoltzmannActionSelector: {key} is missing from the tensordict{hint}")
        if interaction_type() in (InteractionType.DETERMINISTIC, InteractionType.MODE):
            probs = boltzmann_probs(q, 0.0)
            action = q.argmax(-1)
        else:
            probs = boltzmann_probs(q, self.temperature, self.epsilon, self.relative)
            action = torch.multinomial(probs.reshape(-1, q.shape[-1]), 1).reshape(q.shape[:-1])
        entropy = -(probs * probs.clamp_min(1e-12).log()).sum(-1)
        action = torch.where(mask, action, torch.zeros_like(action))
        tensordict.set(self.action_key, action)
        tensordict.set(self.entropy_key, entropy)
        return tensordict
