"""Q head Q(s_j, ., a~_j): one value per action of agent j given its state and mean action."""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torch import nn
from torchrl.modules import MLP


class _QNet(nn.Module):
    """torchrl's ``MLP`` over the concatenated inputs (same layers, initial weights and
    outputs as the hand-written MLP it replaced: measured). The wrapper only keeps the
    parameter keys checkpoints hold (``q_head.module.net.0.weight``). With ``detach_state``
    the first input (the agent state) is detached: the gradient stops at these layers. With
    ``dueling`` the last layer has one more output, the state value ``V``, and the others are
    advantages centred on their mean: ``Q = V + A - mean(A)`` (Wang et al. 2016)."""

    def __init__(
        self,
        in_dim: int,
        hidden: int,
        n_actions: int,
        layers: int,
        detach_state: bool = False,
        dueling: bool = False,
    ):
        super().__init__()
        self.detach_state = detach_state
        self.dueling = dueling
        self.net = MLP(
            in_features=in_dim,
            out_features=n_actions + int(dueling),
            depth=layers - 1,
            num_cells=hidden,
            activation_class=nn.ReLU,
        )

    def forward(self, state: torch.Tensor, *rest: torch.Tensor) -> torch.Tensor:
        """Q values ``[*B, n, A]`` of the state joined with ``rest`` (the mean action)."""
        if self.detach_state:
            state = state.detach()
        out = self.net(state, *rest)  # MLP concatenates several inputs on the last dim
        if not self.dueling:
            return out
        advantage, value = out[..., :-1], out[..., -1:]
        return value + advantage - advantage.mean(-1, keepdim=True)


class QHead(TensorDictModule):
    """``Q(s_j, a_j, a~_j)`` for every action ``a_j`` (paper Eq. 16): an MLP over the agent's
    state features concatenated with its mean action.

    Args:
        state_dim: size of ``state_key`` (the LSTM hidden state by default).
        n_actions: number of discrete actions.
        mean_action: feed ``(group, "mean_action")`` (``False`` gives independent Q-learning).
        detach_state: read a detached copy of the state: this head's loss then trains its own
            layers only, not the trunk that wrote the state (MFAC's actor, see
            :class:`~gamfq_trl.modules.ActorHead`).
        dueling: split the last layer into a state value and action advantages centred on
            their mean (dueling networks, Wang et al. 2016: for states where many actions
            have nearly the same value, such as a prey's moves).

    Reads ``(group, "hidden")`` [and ``(group, "mean_action")``]; writes
    ``(group, "action_value")`` ``[*B, n, A]``.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> q = QHead(state_dim=16, n_actions=21, group="red")
        >>> td = TensorDict({"red": {"hidden": torch.randn(2, 5, 16),
        ...     "mean_action": torch.zeros(2, 5, 21)}}, [2])
        >>> q(td)["red", "action_value"].shape
        torch.Size([2, 5, 21])
    """

    def __init__(
        self,
        state_dim: int,
        n_actions: int,
        hidden: int = 64,
        *,
        layers: int = 2,
        mean_action: bool = True,
        group: str = "agents",
        state_key: NestedKey | None = None,
        out_key: NestedKey | None = None,
        detach_state: bool = False,
        dueling: bool = False,
    ) -> None:
        in_keys = [state_key or (group, "hidden")]
        if mean_action:
            in_keys.append((group, "mean_action"))
        in_dim = state_dim + (n_actions if mean_action else 0)
        super().__init__(
            _QNet(in_dim, hidden, n_actions, layers, detach_state, dueling),
            in_keys=in_keys,
            out_keys=[out_key or (group, "action_value")],
        )
