"""Per-agent LSTM with a carried hidden state (paper Eq. 10).

torchrl's ``LSTMModule`` is not agent-dimension aware (pytorch/rl#2911) and its primer assumes
a single reset key, so this module flattens ``[*B, n]`` into the batch of an ``nn.LSTMCell``.
The state ``(h, c)`` the agent had when it acted is stored with the transition (R2D2's "stored
state"), so a loss can recompute one step from single transitions.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import Composite, Unbounded

if TYPE_CHECKING:
    from torchrl.envs import TensorDictPrimer


class _LSTMCellNet(nn.Module):
    def __init__(self, in_dim: int, hidden: int):
        super().__init__()
        self.cell = nn.LSTMCell(in_dim, hidden)

    def forward(
        self, x: torch.Tensor, h: torch.Tensor, c: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """One LSTM-cell step over any leading dims: ``(h_next, h_next, c_next)`` (the output is
        the hidden state)."""
        lead = x.shape[:-1]
        h1, c1 = self.cell(
            x.reshape(-1, x.shape[-1]), (h.reshape(-1, h.shape[-1]), c.reshape(-1, c.shape[-1]))
        )
        h1 = h1.reshape(*lead, -1)
        c1 = c1.reshape(*lead, -1)
        return h1, h1, c1


class MultiAgentLSTM(TensorDictModule):
    """One LSTM step per agent: ``h_j^t, c_j^t = LSTM(e(o_j^t), h_j^{t-1}, c_j^{t-1})``.

    Reads ``(group, "embedding")``, ``(group, "lstm_h")``, ``(group, "lstm_c")``; writes
    ``(group, "hidden")`` and the carried state to ``("next", group, "lstm_h")`` /
    ``("next", group, "lstm_c")`` (torchrl's recurrent-state convention: the collector's
    ``step_mdp`` moves it to the root for the next step). Resets must write zero states
    (episode start, paper Eq. 10): give ``n_agents`` and torchrl finds the primer through
    :meth:`make_tensordict_primer` (``Collector(..., auto_register_policy_transforms=True)``,
    ``torchrl.modules.utils.get_primers_from_module``), or add :meth:`make_primer` to the env.

    Args:
        in_dim: width of ``(group, "embedding")``.
        hidden: LSTM width.
        group: the agent group.
        n_agents: agents in the group; needed by :meth:`make_tensordict_primer`.
        in_keys, out_keys: override the default keys.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> lstm = MultiAgentLSTM(in_dim=8, hidden=16, group="red")
        >>> td = TensorDict({"red": {"embedding": torch.randn(3, 4, 8),
        ...     "lstm_h": torch.zeros(3, 4, 16), "lstm_c": torch.zeros(3, 4, 16)}}, [3])
        >>> lstm(td)["next", "red", "lstm_h"].shape
        torch.Size([3, 4, 16])
        >>> MultiAgentLSTM(8, 16, group="red", n_agents=4).make_tensordict_primer().primers[
        ...     "red", "lstm_h"].shape
        torch.Size([4, 16])
    """

    def __init__(
        self,
        in_dim: int,
        hidden: int = 64,
        *,
        group: str = "agents",
        n_agents: int | None = None,
        in_keys: list[NestedKey] | None = None,
        out_keys: list[NestedKey] | None = None,
    ) -> None:
        if n_agents is not None and (isinstance(n_agents, bool) or n_agents < 1):
            raise ValueError(f"MultiAgentLSTM n_agents={n_agents!r} must be an int >= 1")
        self.group = group
        self.hidden_size = hidden
        self.n_agents = n_agents
        super().__init__(
            _LSTMCellNet(in_dim, hidden),
            in_keys=in_keys or [(group, "embedding"), (group, "lstm_h"), (group, "lstm_c")],
            out_keys=out_keys
            or [(group, "hidden"), ("next", group, "lstm_h"), ("next", group, "lstm_c")],
        )

    def make_primer(
        self, n_agents: int | None = None, reset_key: str = "_reset"
    ) -> TensorDictPrimer:
        """A ``TensorDictPrimer`` that puts zero ``(h, c)`` for ``n_agents`` agents (default:
        the constructor's) in the tensordict at every (partial) reset."""
        from torchrl.envs import TensorDictPrimer

        n_agents = n_agents if n_agents is not None else self.n_agents
        if n_agents is None:
            raise ValueError(
                f"MultiAgentLSTM(group={self.group!r}) needs n_agents to build its primer: "
                "pass n_agents= to the constructor or to make_primer"
            )
        spec = Unbounded(shape=(n_agents, self.hidden_size))
        return TensorDictPrimer(
            Composite({self.group: Composite(lstm_h=spec, lstm_c=spec.clone(), shape=(n_agents,))}),
            expand_specs=True,
            reset_key=reset_key,
        )

    def make_tensordict_primer(self) -> TensorDictPrimer:
        """torchrl's recurrent-module hook (as ``LSTMModule.make_tensordict_primer``): the
        :meth:`make_primer` of the constructor's ``n_agents``, found by the collector's
        ``auto_register_policy_transforms=True`` and by ``get_primers_from_module``."""
        return self.make_primer()
