"""GAT scheduler f_Sched over each agent and its teammates within R (paper Eq. 12-14)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torch import nn

from gamfq_trl.modules._utils import gather_neighbors, neighbor_pairs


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
        wm = self.proj(message)  # [*B, n, H]
        lead = wm.shape[:-1]
        hidden = wm.shape[-1]
        wm_heads = wm.reshape(*lead, self.heads, self.head_dim)  # [*B, n, h, d]
        # a_S^T [W m_j || W m_k] = a_self . W m_j + a_other . W m_k: both halves are per-agent
        # scalars, so the scores gather a_other . W m, and only the weighted sum gathers W m
        s_self = (wm_heads * self.att_self).sum(-1)  # [*B, n, h]
        s_other = (wm_heads * self.att_other).sum(-1)
        # scores are small ([*B, n, K+1, h]): computed densely, slot 0 is the agent itself
        # (N_j U {j}, Eq. 13), then its K neighbour slots
        nb = neighbor_pairs(index, mask, wm.shape[-2])  # memoised for the whole network pass
        neigh_scores = gather_neighbors(s_other, index, flat_index=nb.flat_index)
        other = torch.cat([s_other.unsqueeze(-2), neigh_scores], dim=-2)
        scores = F.leaky_relu(s_self.unsqueeze(-2) + other, self.negative_slope)
        valid = torch.cat([torch.ones_like(mask[..., :1]), mask], dim=-1)  # [*B, n, K+1]
        scores = scores.masked_fill(~valid.unsqueeze(-1), float("-inf"))
        alpha = torch.softmax(scores, dim=-2)  # over the K+1 slots, [*B, n, K+1, h]
        weighted = alpha[..., :1, :].transpose(-1, -2) * wm_heads  # [*B, n, h, d]
        # the weighted sum of neighbour features, only over the real slots (30-60% of K on
        # battle): gather, scale and add back per agent
        neigh = wm.reshape(-1, hidden).index_select(0, nb.source)
        neigh = neigh.reshape(-1, self.heads, self.head_dim)
        # slot k of agent r is row r (K + 1) + 1 + k = pair id + r + 1 of alpha's [*, h] rows
        # (read in place: the slice alpha[..., 1:, :] would be copied to be flattened)
        a = alpha.reshape(-1, self.heads).index_select(0, nb.pairs + nb.rows + 1)  # [P, h]
        contrib = (a.unsqueeze(-1) * neigh).reshape(-1, hidden)
        summed = wm.new_zeros(wm[..., 0].numel(), hidden).index_add(0, nb.rows, contrib)
        weighted = weighted + summed.reshape(*lead, self.heads, self.head_dim)
        out = F.elu(weighted)  # Eq. 14
        return out.reshape(*lead, -1), alpha.mean(-1)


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
