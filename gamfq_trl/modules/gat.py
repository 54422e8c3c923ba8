"""GAT scheduler f_Sched over each agent and its teammates within R (paper Eq. 12-14)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torch import nn

from gamfq_trl.modules._utils import neighbor_pairs


class _GATLayer(nn.Module):
    def __init__(self, dim: int, hidden: int, heads: int, negative_slope: float = 0.2):
        super().__init__()
        if hidden % heads:
            raise ValueError(f"GAT hidden={hidden} must be divisible by heads={heads}")
        self.heads = heads
        self.head_dim = hidden // heads
        self.proj = nn.Linear(dim, hidden, bias=False)  # W_S, one block per head
        # a_S = [a_self || a_other] per head: LeakyReLU(a^T [W m_j || W m_k])
        self.att_self = nn.Parameter(torch.empty(heads, self.head_dim))
        self.att_other = nn.Parameter(torch.empty(heads, self.head_dim))
        nn.init.xavier_uniform_(self.att_self)
        nn.init.xavier_uniform_(self.att_other)
        self.negative_slope = negative_slope

    def forward(
        self, message: torch.Tensor, index: torch.Tensor, mask: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Eq. 14: each agent's attention-weighted own and neighbour messages, and the
        head-averaged weights ``[*B, n, K+1]`` (own slot first, 0 at masked slots)."""
        wm = self.proj(message)  # [*B, n, H]
        lead = wm.shape[:-1]
        hidden = wm.shape[-1]
        wm_heads = wm.reshape(*lead, self.heads, self.head_dim)  # [*B, n, h, d]
        # a_S^T [W m_j || W m_k] = a_self . W m_j + a_other . W m_k: both halves are per-agent
        # scalars, so the scores gather a_other . W m, and only the weighted sum gathers W m
        s_self = (wm_heads * self.att_self).sum(-1)  # [*B, n, h]
        s_other = (wm_heads * self.att_other).sum(-1)
        # the scores, the softmax over N_j U {j} (Eq. 13) and the weighted sum run on the
        # agent's own slot and its real neighbour pairs only (on battle 30-60% of the K slots
        # hold a teammate within R), not on dense [*B, n, K+1, h] slots
        nb = neighbor_pairs(index, mask, wm.shape[-2])  # memoised for the whole network pass
        heads = self.heads
        s_self, s_other = s_self.reshape(-1, heads), s_other.reshape(-1, heads)  # [N, h]
        own = F.leaky_relu(s_self + s_other, self.negative_slope)  # [N, h]
        pair = s_self.index_select(0, nb.rows) + s_other.index_select(0, nb.source)
        pair = F.leaky_relu(pair, self.negative_slope, inplace=True)  # [P, h]
        rows_h = nb.rows.unsqueeze(-1).expand(-1, heads)
        with torch.no_grad():  # a per-agent shift: the softmax and its gradient ignore it
            top = own.scatter_reduce(0, rows_h, pair, "amax")
        e_own = (own - top).exp()
        e_pair = (pair - top.index_select(0, nb.rows)).exp()
        total = e_own.index_add(0, nb.rows, e_pair)
        a_own = e_own / total  # [N, h]
        a_pair = e_pair / total.index_select(0, nb.rows)  # [P, h]
        weighted = a_own.unsqueeze(-1) * wm_heads.reshape(-1, heads, self.head_dim)
        neigh = wm.reshape(-1, hidden).index_select(0, nb.source)
        contrib = a_pair.unsqueeze(-1) * neigh.reshape(-1, heads, self.head_dim)
        out = F.elu(weighted.index_add(0, nb.rows, contrib))  # Eq. 14
        # head-averaged weights in the [*B, n, K+1] slot layout (0 at the masked slots)
        k = index.shape[-1]
        neigh_weight = wm.new_zeros(mask.numel()).index_copy(0, nb.pairs, a_pair.mean(-1))
        weight = torch.cat([a_own.mean(-1, keepdim=True), neigh_weight.reshape(-1, k)], dim=-1)
        return out.reshape(*lead, -1), weight.reshape(*lead, k + 1)


class GATScheduler(TensorDictModule):
    """Graph-attention encoder over an agent and its neighbours (paper Eq. 13-14).

    ``alpha_ij = softmax_j(LeakyReLU(a_S^T [W_S m_i || W_S m_j]))`` over ``N_j U {j}`` and
    ``e_j = ELU(sum_i alpha_ij W_S m_i)``, with ``heads`` independent heads concatenated
    (``hidden`` in total). Masked neighbour slots get zero weight.

    Reads ``(group, "message")`` ``[*B, n, dim]``, ``(group, "neighbor_index")`` and
    ``(group, "neighbor_mask")`` ``[*B, n, K]``; writes ``(group, "node_feature")``
    ``[*B, n, hidden]`` and ``(group, "gat_weight")`` ``[*B, n, K+1]`` (head-averaged alpha,
    slot 0 is the agent itself).

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> gat = GATScheduler(dim=16, hidden=64, heads=4, group="red")
        >>> td = TensorDict({"red": {"message": torch.randn(2, 5, 16),
        ...     "neighbor_index": torch.randint(0, 5, (2, 5, 3)),
        ...     "neighbor_mask": torch.ones(2, 5, 3, dtype=torch.bool)}}, [2])
        >>> gat(td)["red", "node_feature"].shape
        torch.Size([2, 5, 64])
    """

    def __init__(
        self,
        dim: int = 64,
        hidden: int = 64,
        heads: int = 4,
        *,
        group: str = "agents",
        in_keys: list[NestedKey] | None = None,
        out_keys: list[NestedKey] | None = None,
    ) -> None:
        super().__init__(
            _GATLayer(dim, hidden, heads),
            in_keys=in_keys
            or [(group, "message"), (group, "neighbor_index"), (group, "neighbor_mask")],
            out_keys=out_keys or [(group, "node_feature"), (group, "gat_weight")],
        )
