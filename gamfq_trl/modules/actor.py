"""Actor head of the mean-field actor-critic: policy logits ``pi(. | s_j, a~_j)``."""

from __future__ import annotations

from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey

from gamfq_trl.modules.q_head import _QNet


class ActorHead(TensorDictModule):
    """An MLP over the agent's state features and mean action giving policy logits.

    Reads ``(group, "hidden")`` and ``(group, "mean_action")``; writes ``(group, "logits")``.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> actor = ActorHead(state_dim=16, n_actions=21, group="red")
        >>> td = TensorDict({"red": {"hidden": torch.randn(2, 5, 16),
        ...     "mean_action": torch.zeros(2, 5, 21)}}, [2])
        >>> actor(td)["red", "logits"].shape
        torch.Size([2, 5, 21])
    """

    def __init__(
        self,
        state_dim: int,
        n_actions: int,
        hidden: int = 64,
        *,
        layers: int = 2,
        group: str = "agents",
        state_key: NestedKey | None = None,
    ) -> None:
        super().__init__(
            _QNet(state_dim + n_actions, hidden, n_actions, layers),
            in_keys=[state_key or (group, "hidden"), (group, "mean_action")],
            out_keys=[(group, "logits")],
        )
