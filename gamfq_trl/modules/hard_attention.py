"""Hard attention: an MLP over pairs (e_j || e_i) and a straight-through Gumbel-softmax that
gives g_ij in {0, 1} (paper section 4.1, after Eq. 14)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from tensordict.nn import TensorDictModule
from tensordict.nn.probabilistic import InteractionType, interaction_type
from tensordict.utils import NestedKey
from torch import nn

from gamfq_trl.modules._utils import gather_neighbors


class _HardAttentionNet(nn.Module):
    def __init__(self, dim: int, hidden: int, tau: float):
        super().__init__()
        self.norm = nn.LayerNorm(2 * dim)  # the paper's "layer-normalized" pair features
        self.mlp = nn.Sequential(nn.Linear(2 * dim, hidden), nn.ReLU(), nn.Linear(hidden, 2))
        self.tau = tau

    def pair_logits(self, feature: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
        """``MLP(LN(e_j || e_i))`` for every agent j and neighbour slot, ``[*B, n, K, 2]``.

        Exact, but without materialising the ``[*B, n, K, 2D]`` pair features: the first
        linear layer of LN-then-Linear splits into per-agent projections, and the pair's
        LayerNorm statistics come from per-agent sums. The pair MLP is the hot spot of the
        GAMFQ update; this makes its first layer O(K H) per agent instead of O(K D H).
        """
        d = feature.shape[-1]
        first = self.mlp[0]
        w = first.weight * self.norm.weight  # fold the LN gain into the linear layer
        w_own, w_other = w[:, :d], w[:, d:]
        bias = first.bias + first.weight @ self.norm.bias
        proj_own = feature @ w_own.T  # [*B, n, H]
        proj_other = feature @ w_other.T
        w_sum = w.sum(-1)  # the projection of the pair mean
        stats = torch.stack([feature.sum(-1), feature.pow(2).sum(-1)], dim=-1)  # [*B, n, 2]
        gathered = gather_neighbors(torch.cat([proj_other, stats], dim=-1), index)
        other, other_stats = gathered[..., :-2], gathered[..., -2:]
        total = stats.unsqueeze(-2) + other_stats  # [*B, n, K, 2]
        mean = total[..., :1] / (2 * d)
        var = (total[..., 1:] / (2 * d) - mean.pow(2)).clamp_min(0.0)
        inv_std = torch.rsqrt(var + self.norm.eps)
        hidden = (proj_own.unsqueeze(-2) + other - mean * w_sum) * inv_std + bias
        return self.mlp[2](self.mlp[1](hidden))

    def forward(
        self, feature: torch.Tensor, index: torch.Tensor, mask: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        logits = self.pair_logits(feature, index)  # [*B, n, K, 2]
        itype = interaction_type()
        if itype in (InteractionType.DETERMINISTIC, InteractionType.MODE):
            keep = (logits[..., 1] > logits[..., 0]).to(feature.dtype)
        else:
            # straight-through: the forward pass is one-hot, gradients flow via the softmax
            keep = F.gumbel_softmax(logits, tau=self.tau, hard=True, dim=-1)[..., 1]
        keep = keep * mask.to(keep.dtype)
        return keep, logits[..., 1] - logits[..., 0]


class HardAttention(TensorDictModule):
    """Select the neighbours that matter: ``g_ij = GumbelSoftmax(MLP(LN(e_j || e_i)))``.

    Sampling uses the Gumbel-softmax with a straight-through estimator (hard 0/1 forward, soft
    gradient), so the Q error trains this MLP and the GAT below it. Under
    ``set_interaction_type("deterministic")`` (evaluation) the gate is the argmax, without
    noise. Masked (absent or dead) neighbour slots are never selected.

    Reads ``(group, "node_feature")``, ``(group, "neighbor_index")``,
    ``(group, "neighbor_mask")``; writes ``(group, "gate")`` ``[*B, n, K]`` (float 0/1) and
    ``(group, "gate_logit")`` ``[*B, n, K]`` (keep minus drop logit).

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> att = HardAttention(dim=8, group="red")
        >>> td = TensorDict({"red": {"node_feature": torch.randn(2, 5, 8),
        ...     "neighbor_index": torch.randint(0, 5, (2, 5, 3)),
        ...     "neighbor_mask": torch.tensor([True, True, False]).expand(2, 5, 3)}}, [2])
        >>> gate = att(td)["red", "gate"]
        >>> bool(((gate == 0) | (gate == 1)).all()), bool((gate[..., 2] == 0).all())
        (True, True)
    """

    def __init__(
        self,
        dim: int = 64,
        hidden: int = 64,
        *,
        tau: float = 1.0,
        group: str = "agents",
        in_keys: list[NestedKey] | None = None,
        out_keys: list[NestedKey] | None = None,
    ) -> None:
        super().__init__(
            _HardAttentionNet(dim, hidden, tau),
            in_keys=in_keys
            or [(group, "node_feature"), (group, "neighbor_index"), (group, "neighbor_mask")],
            out_keys=out_keys or [(group, "gate"), (group, "gate_logit")],
        )
