"""Hard attention: an MLP over pairs (e_j || e_i) and a straight-through Gumbel-softmax that
gives g_ij in {0, 1} (paper section 4.1, after Eq. 14)."""

from __future__ import annotations

import torch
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

    def pair_logits(
        self, feature: torch.Tensor, index: torch.Tensor, pairs: torch.Tensor | None = None
    ) -> torch.Tensor:
        """``MLP(LN(e_j || e_i))`` for every agent j and neighbour slot, ``[*B, n, K, 2]``;
        with ``pairs`` (flat ids of ``(batch, agent, slot)``) only for those, ``[P, 2]``.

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
        w_sum = w.sum(-1)  # the projection of the pair mean
        # per-agent halves of the pair's LayerNorm statistics: sum x / 2D and sum x^2 / 2D
        stats = torch.stack([feature.sum(-1), feature.pow(2).sum(-1)], dim=-1) / (2 * d)
        own = torch.cat([feature @ w_own.T, stats], dim=-1)  # [*B, n, H+2]
        other = torch.cat([feature @ w_other.T, stats], dim=-1)
        if pairs is None:
            own, other = own.unsqueeze(-2), gather_neighbors(other, index)  # [*B, n, K, H+2]
        else:
            own = own.reshape(-1, own.shape[-1]).index_select(0, pairs // index.shape[-1])
            other = gather_neighbors(other, index, pairs)  # [P, H+2]
        total = own[..., -2:] + other[..., -2:]
        mean = total[..., :1]
        inv_std = torch.rsqrt((total[..., 1:] - mean.pow(2)).clamp_min(0.0) + self.norm.eps)
        # ((own + other) - mean w_sum) * inv_std + bias, with fused kernels (3 passes over
        # the pairs instead of 5): the pair work dominates the GAMFQ update
        centred = torch.addcmul(own[..., :-2] + other[..., :-2], mean, w_sum, value=-1.0)
        hidden = torch.addcmul(bias, centred, inv_std)
        return self.mlp[2](self.mlp[1](hidden))

    def forward(
        self, feature: torch.Tensor, index: torch.Tensor, mask: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        # only the real neighbour slots are computed (on battle 30-60% of the K slots hold a
        # teammate within R); the others get gate 0 and logit 0. (nonzero syncs with the host
        # on a GPU; on the CPU this is 3x cheaper than the dense pairs.)
        pairs = mask.reshape(-1).nonzero().squeeze(-1)
        logits = self.pair_logits(feature, index, pairs)  # [P, 2]
        diff = logits[:, 1] - logits[:, 0]
        itype = interaction_type()
        if itype in (InteractionType.DETERMINISTIC, InteractionType.MODE):
            keep = (diff > 0).to(feature.dtype)
        else:
            # Two-class straight-through Gumbel-softmax, in its exact binary form:
            # softmax((l + g) / tau)[1] = sigmoid((l1 - l0 + g1 - g0) / tau) and g1 - g0 of two
            # Gumbel(0, 1) draws is Logistic(0, 1). Forward: the hard 0/1 sample; backward:
            # the gradient of the soft one (what F.gumbel_softmax(hard=True) does, without its
            # slow softmax over a last dim of size 2).
            u = torch.rand_like(diff).clamp_(1e-6, 1.0 - 1e-6)
            soft = torch.sigmoid((diff + torch.log(u) - torch.log1p(-u)) / self.tau)
            keep = (soft > 0.5).to(soft.dtype) - soft.detach() + soft
        full = keep.new_zeros(2, mask.numel())
        full = full.index_copy(1, pairs, torch.stack([keep, diff]))
        return full[0].reshape(mask.shape), full[1].reshape(mask.shape)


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
