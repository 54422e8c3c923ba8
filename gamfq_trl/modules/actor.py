"""Actor head of the mean-field actor-critic: policy logits ``pi(. | s_j, a~_j)``."""

from __future__ import annotations

from tensordict.utils import NestedKey

from gamfq_trl.modules.q_head import QHead


class ActorHead(QHead):
    """An MLP over the agent's state features and mean action giving policy logits (the
    :class:`QHead` architecture, writing ``(group, "logits")``).

    With ``detach_state`` the actor reads a detached copy of the state features: the policy
    gradient and the entropy bonus train the actor's own layers only, and the shared trunk
    (encoder, LSTM) is trained by the critic's TD loss alone.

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
        detach_state: bool = False,
    ) -> None:
        super().__init__(
            state_dim,
            n_actions,
            hidden,
            layers=layers,
            group=group,
            state_key=state_key,
            out_key=(group, "logits"),
            detach_state=detach_state,
        )
