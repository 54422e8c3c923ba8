"""Hard attention: an MLP over pairs (e_j || e_i) and a binary gate g_ij in {0, 1} sampled with
P(keep) = sigmoid(l_1 - l_0) (paper section 4.1, after Eq. 14).

Two gradient estimators (``HardAttention(estimator=...)``):

* ``"straight_through"`` (the paper): a two-class straight-through Gumbel-softmax, hard 0/1
  forward and the soft sample's gradient backward, so the TD error trains the gate through
  the mean action. With the normalised mean ``a~ = sum_k g_k a_k / sum_k g_k`` this gradient
  is biased towards "keep": ``d a~ / d g_k = (a_k - a~) / C``, a dropped slot is pushed
  towards the fuller (lower-variance) mean whatever the neighbours carry, and keep-all is
  absorbing (issue 11; measured in ``tests/test_gate_selection.py``).
* ``"score_function"``: the hard sample carries no gradient; the module also writes
  ``log p(g)`` per slot, and the loss adds a REINFORCE term
  ``(l_j - b).detach() * sum_k log p(g_jk)`` with the agent's own TD error ``l_j``
  (:class:`~gamfq_trl.objectives.MeanFieldDQNLoss`, ``gate_score_coef``). It is unbiased for
  the gradient of the expected TD error over the gate's samples.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from tensordict.nn import TensorDictModule
from tensordict.nn.probabilistic import InteractionType, interaction_type
from tensordict.utils import NestedKey
from torch import nn

from gamfq_trl.modules._utils import (
    NeighborPairs,
    flat_neighbor_index,
    gather_neighbors,
    neighbor_pairs,
)

ESTIMATORS = ("straight_through", "score_function")


class _HardAttentionNet(nn.Module):
    def __init__(self, dim: int, hidden: int, tau: float, estimator: str):
        super().__init__()
        self.estimator = estimator
        self.norm = nn.LayerNorm(2 * dim)  # the paper's "layer-normalized" pair features
        self.mlp = nn.Sequential(nn.Linear(2 * dim, hidden), nn.ReLU(), nn.Linear(hidden, 2))
        self.tau = tau

    def pair_logits(
        self,
        feature: torch.Tensor,
        index: torch.Tensor,
        pairs: torch.Tensor | NeighborPairs | None = None,
    ) -> torch.Tensor:
        """``MLP(LN(e_j || e_i))`` for every agent j and neighbour slot, ``[*B, n, K, 2]``;
        with ``pairs`` (flat ids of ``(batch, agent, slot)``, or their
        :func:`~gamfq_trl.modules._utils.neighbor_pairs`) only for those, ``[P, 2]``.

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
        own, other = feature @ w_own.T, feature @ w_other.T  # [*B, n, H]
        # projections and statistics are gathered apart, not as one [.., H+2] tensor: the
        # backward of slices of the gathered pairs would zero-fill [P, H+2] tensors
        if pairs is None:
            flat = flat_neighbor_index(index, feature.shape[-2])
            own_stats, own = stats.unsqueeze(-2), own.unsqueeze(-2)
            other_stats = gather_neighbors(stats, index, flat_index=flat)  # [*B, n, K, 2]
            other = gather_neighbors(other, index, flat_index=flat)  # [*B, n, K, H]
        else:
            if isinstance(pairs, NeighborPairs):
                rows, source = pairs.rows, pairs.source
            else:
                rows = pairs // index.shape[-1]
                source = flat_neighbor_index(index, feature.shape[-2]).index_select(0, pairs)
            own_stats = stats.reshape(-1, 2).index_select(0, rows)  # [P, 2]
            other_stats = stats.reshape(-1, 2).index_select(0, source)
            own = own.reshape(-1, own.shape[-1]).index_select(0, rows)  # [P, H]
            other = other.reshape(-1, other.shape[-1]).index_select(0, source)
        total = own_stats + other_stats
        mean = total[..., :1]
        inv_std = torch.rsqrt((total[..., 1:] - mean.pow(2)).clamp_min(0.0) + self.norm.eps)
        # ((own + other) - mean w_sum) * inv_std + bias, with fused kernels (3 passes over
        # the pairs instead of 5): the pair work dominates the GAMFQ update. On the real
        # pairs the gathered rows are fresh tensors that no backward needs: the sum, the
        # centring and the ReLU are done in place (large [P, H] allocations page-fault)
        if pairs is None:
            centred = torch.addcmul(own + other, mean, w_sum, value=-1.0)
            return self.mlp[2](self.mlp[1](torch.addcmul(bias, centred, inv_std)))
        centred = own.add_(other).addcmul_(mean, w_sum, value=-1.0)
        return self.mlp[2](torch.addcmul(bias, centred, inv_std).relu_())

    def pair_logit_diff(self, feature: torch.Tensor, pairs: NeighborPairs) -> torch.Tensor:
        """The keep minus drop logit of :meth:`pair_logits` on the real pairs, ``[P]``, in
        fewer passes over the pairs (the same function, other rounding): each agent's
        projections are centred by its half of the pair mean before they are gathered (the
        pair mean is the sum of the two halves), and the two output units are one
        difference vector (``l_1 - l_0 = h . (w_1 - w_0) + b_1 - b_0``)."""
        d = feature.shape[-1]
        first, last = self.mlp[0], self.mlp[2]
        w = first.weight * self.norm.weight  # fold the LN gain into the linear layer
        bias = first.bias + first.weight @ self.norm.bias
        w_sum = w.sum(-1)  # the projection of the pair mean
        flat = feature.reshape(-1, d)
        # per-agent halves of the pair's LayerNorm statistics: sum x / 2D and sum x^2 / 2D
        stats = torch.stack([flat.sum(-1), flat.pow(2).sum(-1)], dim=-1) / (2 * d)  # [N, 2]
        half_mean = stats[:, :1]
        own = torch.addcmul(flat @ w[:, :d].T, half_mean, w_sum, value=-1.0)  # [N, H]
        other = torch.addcmul(flat @ w[:, d:].T, half_mean, w_sum, value=-1.0)
        total = stats.index_select(0, pairs.rows) + stats.index_select(0, pairs.source)
        mean = total[:, :1]
        inv_std = torch.rsqrt((total[:, 1:] - mean.pow(2)).clamp_min(0.0) + self.norm.eps)
        # the gathered rows are fresh tensors that no backward needs: summed in place
        centred = own.index_select(0, pairs.rows).add_(other.index_select(0, pairs.source))
        hidden = torch.addcmul(bias, centred, inv_std).relu_()  # [P, H]
        # (the bias expanded: addmv of a 0-dim bias over P = 0 pairs returns a 0-dim tensor)
        bias_diff = (last.bias[1] - last.bias[0]).expand(hidden.shape[0])
        return torch.addmv(bias_diff, hidden, last.weight[1] - last.weight[0])

    def forward(self, *tensors: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """Per neighbour slot: the hard gate, the keep-minus-drop logit and (score-function
        estimator) the gate's log-probability; 0 at slots without a real neighbour."""
        # the pair features: the feature tensors concatenated, then neighbour index and mask
        *features, index, mask = tensors
        feature = features[0] if len(features) == 1 else torch.cat(features, dim=-1)
        # only the real neighbour slots are computed (on battle 30-60% of the K slots hold a
        # teammate within R); the others get gate 0 and logit 0. (nonzero syncs with the host
        # on a GPU; on the CPU this is 3x cheaper than the dense pairs.)
        nb = neighbor_pairs(index, mask, feature.shape[-2])  # the GAT's, when it ran before
        pairs = nb.pairs
        diff = self.pair_logit_diff(feature, nb)  # [P]
        itype = interaction_type()
        deterministic = itype in (InteractionType.DETERMINISTIC, InteractionType.MODE)
        if deterministic:
            keep = (diff > 0).to(feature.dtype)
        else:
            # Two-class Gumbel-softmax, in its exact binary form: softmax((l + g) / tau)[1] =
            # sigmoid((l1 - l0 + g1 - g0) / tau) and g1 - g0 of two Gumbel(0, 1) draws is
            # Logistic(0, 1), so the hard sample is Bernoulli(sigmoid(l1 - l0)) for any tau.
            u = torch.rand_like(diff).clamp_(1e-6, 1.0 - 1e-6)
            noisy = diff + torch.log(u) - torch.log1p(-u)
            if self.estimator == "straight_through":
                # forward the hard 0/1 sample, backward the soft one's gradient (what
                # F.gumbel_softmax(hard=True) does, without its slow softmax over 2 classes)
                soft = torch.sigmoid(noisy / self.tau)
                keep = (soft > 0.5).to(soft.dtype) - soft.detach() + soft
            else:
                keep = (noisy > 0).to(diff.dtype)
        rows = [keep, diff]
        if self.estimator == "score_function":
            # log p(g) = log sigmoid(+-diff): the REINFORCE term's handle on the gate MLP
            rows.append(F.logsigmoid(torch.where(keep > 0.5, diff, -diff)))
        if keep.requires_grad or not diff.requires_grad:
            full = keep.new_zeros(len(rows), mask.numel()).index_copy(1, pairs, torch.stack(rows))
            return tuple(row.reshape(mask.shape) for row in full)
        # a gate without gradient (score function, evaluation) is scattered on its own: in the
        # stack with the logits it would require grad, and the backward pass would run through
        # the mean action for nothing
        gate = keep.new_zeros(mask.numel()).index_copy(0, pairs, keep)
        full = keep.new_zeros(len(rows) - 1, mask.numel()).index_copy(
            1, pairs, torch.stack(rows[1:])
        )
        return tuple(row.reshape(mask.shape) for row in (gate, *full))


class HardAttention(TensorDictModule):
    """Select the neighbours that matter: ``g_ij = GumbelSoftmax(MLP(LN(e_j || e_i)))``.

    The gate is sampled with P(keep) = ``sigmoid(gate_logit)``. With
    ``estimator="straight_through"`` (the paper) the Gumbel-softmax's soft gradient trains this
    MLP and the GAT below it through the mean action; with ``"score_function"`` the sample
    carries no gradient and the module also writes ``(group, "gate_log_prob")`` (``log p`` of
    the sampled value per slot, 0 at masked slots) for the loss's REINFORCE term (see the
    module docstring for why). Under ``set_interaction_type("deterministic")`` (evaluation)
    the gate is the argmax, without noise. Masked (absent or dead) neighbour slots are never
    selected.

    Reads the pair features ``feature_keys`` (default ``[(group, "node_feature")]``; several
    keys are concatenated, e.g. the GAT feature and the agent's own message, so that the gate
    can tell neighbours apart whose GAT features are the same mixture of one neighbourhood),
    ``(group, "neighbor_index")``, ``(group, "neighbor_mask")``; writes ``(group, "gate")``
    ``[*B, n, K]`` (float 0/1), ``(group, "gate_logit")`` ``[*B, n, K]`` (keep minus drop logit, 0 at masked slots) and,
    for the score function, ``(group, "gate_log_prob")`` ``[*B, n, K]``.

    Args:
        dim: width of the pair features (the sum over ``feature_keys``).
        hidden: width of the pair MLP.
        tau: Gumbel-softmax temperature; it only scales the straight-through gradient (the
            hard sample is Bernoulli(sigmoid(logit)) for any ``tau``).
        estimator: ``"straight_through"`` or ``"score_function"``.
        group: the agent group of the default keys.
        feature_keys: the keys concatenated into the pair features.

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
        estimator: str = "straight_through",
        group: str = "agents",
        feature_keys: list[NestedKey] | None = None,
        in_keys: list[NestedKey] | None = None,
        out_keys: list[NestedKey] | None = None,
    ) -> None:
        if estimator not in ESTIMATORS:
            raise ValueError(f"HardAttention estimator={estimator!r} is not one of {ESTIMATORS}")
        default_out = [(group, "gate"), (group, "gate_logit")]
        if estimator == "score_function":
            default_out.append((group, "gate_log_prob"))
        super().__init__(
            _HardAttentionNet(dim, hidden, tau, estimator),
            in_keys=in_keys
            or list(feature_keys or [(group, "node_feature")])
            + [(group, "neighbor_index"), (group, "neighbor_mask")],
            out_keys=out_keys or default_out,
        )
