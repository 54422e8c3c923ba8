"""Mean-action aggregators: how an agent summarises its neighbours' previous actions.

* :class:`MeanActionAggregator`: ``a~_j = sum_k g_jk a_k / sum_k g_jk`` (paper Eq. 15), zeros
  when no neighbour is kept. Without a gate key every masked-in neighbour counts (MFQ / MFAC
  with a fixed observation radius).
* :class:`RandomGate`: keeps each neighbour with probability ``p`` (what the authors' code
  effectively ran, since its attention was never trained).
* :class:`DirichletMeanAction`: POMFQ(FOR) (paper Eq. 6), per-agent Dirichlet counts of the
  neighbours' actions accumulated over the episode, mean of ``U`` samples.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import torch
from tensordict.nn import TensorDictModule
from tensordict.utils import NestedKey
from torch import nn
from torchrl.data import Composite, Unbounded

if TYPE_CHECKING:
    from torchrl.envs import TensorDictPrimer

from gamfq_trl.modules._utils import gather_neighbors, neighbor_pairs


def masked_mean_action(
    pool_actions: torch.Tensor, index: torch.Tensor, weight: torch.Tensor
) -> torch.Tensor:
    """``sum_k w_jk a_{index_jk} / sum_k w_jk`` with zeros where ``sum_k w_jk == 0``.

    Args:
        pool_actions: ``[*B, n_pool, A]`` one-hot previous actions of the agents indexed.
        index: ``[*B, n, K]`` neighbour indices into ``n_pool``.
        weight: ``[*B, n, K]`` 0/1 weights (mask times gate); gradients flow through it.
    """
    neigh = gather_neighbors(pool_actions, index)  # [*B, n, K, A]
    total = torch.matmul(weight.unsqueeze(-2), neigh).squeeze(-2)  # einsum is slower here
    count = weight.sum(-1, keepdim=True)
    return total / count.clamp_min(1.0)


class _MeanActionNet(nn.Module):
    def __init__(self, n_pool_keys: int, gated: bool):
        super().__init__()
        self.n_pool_keys = n_pool_keys
        self.gated = gated

    def forward(self, *tensors: torch.Tensor) -> torch.Tensor:
        """``[*B, n, A]`` mean of the previous actions of each agent's kept neighbours, from
        the action pools, ``neighbor_index``, ``neighbor_mask`` (and the gate when gated)."""
        pool = torch.cat(tensors[: self.n_pool_keys], dim=-2)
        index, mask = tensors[self.n_pool_keys], tensors[self.n_pool_keys + 1]
        weight = mask.to(pool.dtype)
        if self.gated:
            weight = weight * tensors[self.n_pool_keys + 2]
        # masked_mean_action over the real slots only (on battle 30-60% of K): the same sums
        # (exactly, for the one-hot actions and 0/1 weights of the envs), without gathering
        # and multiplying the [*B, n, K, A] neighbour actions
        n_actions = pool.shape[-1]
        nb = neighbor_pairs(index, mask, pool.shape[-2])
        neigh = pool.reshape(-1, n_actions).index_select(0, nb.source)  # [P, A]
        if self.gated:
            neigh = neigh * weight.reshape(-1).index_select(0, nb.pairs).unsqueeze(-1)
        total = pool.new_zeros(mask[..., 0].numel(), n_actions).index_add(0, nb.rows, neigh)
        total = total.reshape(*mask.shape[:-1], n_actions)
        return total / weight.sum(-1, keepdim=True).clamp_min(1.0)


class MeanActionAggregator(TensorDictModule):
    """Mean of the previous actions of the selected neighbours (paper Eq. 15).

    Args:
        group: the agent group.
        prev_action_keys: keys of the one-hot previous actions that ``neighbor_index`` points
            into, concatenated along the agent dim (default ``[(group, "prev_action")]``;
            with the env's ``neighborhood="all"`` pass every group's key in group order).
        gate_key: optional ``[*B, n, K]`` 0/1 gate (e.g. ``(group, "gate")`` from
            :class:`~gamfq_trl.modules.HardAttention`); ``None`` averages all neighbours.

    Writes ``(group, "mean_action")`` ``[*B, n, A]``; masked neighbours never contribute.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> agg = MeanActionAggregator(group="red")
        >>> prev = torch.eye(3)[[0, 1, 2]].unsqueeze(0)  # 3 agents, actions 0, 1, 2
        >>> td = TensorDict({"red": {"prev_action": prev,
        ...     "neighbor_index": torch.tensor([[[1, 2], [0, 0], [0, 1]]]),
        ...     "neighbor_mask": torch.tensor([[[True, True], [True, False], [False, False]]])}},
        ...     [1])
        >>> agg(td)["red", "mean_action"][0]
        tensor([[0.0000, 0.5000, 0.5000],
                [1.0000, 0.0000, 0.0000],
                [0.0000, 0.0000, 0.0000]])
    """

    def __init__(
        self,
        *,
        group: str = "agents",
        prev_action_keys: Sequence[NestedKey] | None = None,
        gate_key: NestedKey | None = None,
        out_key: NestedKey | None = None,
    ) -> None:
        pool = list(prev_action_keys or [(group, "prev_action")])
        in_keys = pool + [(group, "neighbor_index"), (group, "neighbor_mask")]
        if gate_key is not None:
            in_keys.append(gate_key)
        super().__init__(
            _MeanActionNet(len(pool), gate_key is not None),
            in_keys=in_keys,
            out_keys=[out_key or (group, "mean_action")],
        )


class _RandomGateNet(nn.Module):
    def __init__(self, p: float):
        super().__init__()
        self.p = p

    def forward(self, mask: torch.Tensor) -> torch.Tensor:
        """A float gate, 1 on each real slot of ``mask`` with probability ``p``, else 0."""
        keep = torch.rand(mask.shape, device=mask.device) < self.p
        return (keep & mask).float()


class RandomGate(TensorDictModule):
    """Bernoulli(``p``) gate over neighbour slots, the ablation of the learned attention.

    Reads ``(group, "neighbor_mask")``, writes ``(group, "gate")``. Draws from torch's global
    generator (seeded by the run). Has no parameters.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"red": {"neighbor_mask": torch.ones(1, 4, 6, dtype=torch.bool)}}, [1])
        >>> RandomGate(group="red")(td)["red", "gate"].shape
        torch.Size([1, 4, 6])
    """

    def __init__(self, p: float = 0.5, *, group: str = "agents") -> None:
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"RandomGate p={p} must be in [0, 1]")
        super().__init__(
            _RandomGateNet(p), in_keys=[(group, "neighbor_mask")], out_keys=[(group, "gate")]
        )


class _DirichletNet(nn.Module):
    def __init__(self, n_pool_keys: int, n_samples: int, prior: float):
        super().__init__()
        self.n_pool_keys = n_pool_keys
        self.n_samples = n_samples
        self.prior = prior

    def forward(self, *tensors: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The Dirichlet-sampled mean action and the updated per-agent action counts."""
        pool = torch.cat(tensors[: self.n_pool_keys], dim=-2)
        index, mask, counts = tensors[self.n_pool_keys : self.n_pool_keys + 3]
        neigh = gather_neighbors(pool, index) * mask.unsqueeze(-1).to(pool.dtype)
        counts = counts + neigh.sum(-2)  # Bayesian update with this step's observations
        concentration = counts + self.prior
        samples = torch.distributions.Dirichlet(concentration).sample((self.n_samples,))
        return samples.mean(0), counts


class DirichletMeanAction(TensorDictModule):
    """POMFQ(FOR) mean action (paper Eq. 6): ``a~_j = 1/U sum_i theta_i``,
    ``theta_i ~ Dir(eta + c_j)``, where ``c_j`` counts the actions of ``j``'s neighbours seen so
    far in the episode.

    Reads the previous actions, ``(group, "neighbor_index")``, ``(group, "neighbor_mask")`` and
    the carried counts ``(group, "dirichlet_counts")``; writes ``(group, "mean_action")`` and
    ``("next", group, "dirichlet_counts")``. Counts start at zero every episode through the
    primer: :meth:`make_tensordict_primer` (with ``n_agents``; found by torchrl's collector with
    ``auto_register_policy_transforms=True``) or :meth:`make_primer` added to the env. Samples come from torch's global generator, seeded by the run (the
    reference code's fixed sampler seed made POMFQ deterministic).

    The ``U`` draws per agent (``U x n x A`` gamma samples) are most of POMFQ's cost, and the
    module has no parameters, so the training loss need not run it on every pass: with
    POMFQ's default (``algo.resample_mean_action=false``, ``MeanFieldDQNLoss``
    ``reuse_mean_action=True``) the ``(group, "mean_action")`` written here when acting is
    kept in the replay entry and read back for ``Q(s, a, a~)``, and the module runs once on
    ``s'`` for both next-state passes. The module itself always samples when called.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> d = DirichletMeanAction(n_actions=3, group="red", n_samples=100)
        >>> td = TensorDict({"red": {"prev_action": torch.eye(3)[[0, 0, 1]].unsqueeze(0),
        ...     "neighbor_index": torch.tensor([[[1], [0], [0]]]),
        ...     "neighbor_mask": torch.ones(1, 3, 1, dtype=torch.bool),
        ...     "dirichlet_counts": torch.zeros(1, 3, 3)}}, [1])
        >>> d(td)["next", "red", "dirichlet_counts"][0, 2]
        tensor([1., 0., 0.])
    """

    def __init__(
        self,
        n_actions: int,
        *,
        group: str = "agents",
        n_samples: int = 100,
        prior: float = 1.0,
        prev_action_keys: Sequence[NestedKey] | None = None,
        n_agents: int | None = None,
    ) -> None:
        if n_agents is not None and (isinstance(n_agents, bool) or n_agents < 1):
            raise ValueError(f"DirichletMeanAction n_agents={n_agents!r} must be an int >= 1")
        self.n_agents = n_agents
        if n_samples < 1:
            raise ValueError(f"DirichletMeanAction n_samples={n_samples} must be >= 1")
        if prior <= 0:
            raise ValueError(f"DirichletMeanAction prior={prior} must be > 0")
        self.group = group
        self.n_actions = n_actions
        pool = list(prev_action_keys or [(group, "prev_action")])
        super().__init__(
            _DirichletNet(len(pool), n_samples, prior),
            in_keys=pool
            + [(group, "neighbor_index"), (group, "neighbor_mask"), (group, "dirichlet_counts")],
            out_keys=[(group, "mean_action"), ("next", group, "dirichlet_counts")],
        )

    def make_primer(
        self, n_agents: int | None = None, reset_key: str = "_reset"
    ) -> TensorDictPrimer:
        """A ``TensorDictPrimer`` writing zero counts for ``n_agents`` agents (default: the
        constructor's) at every (partial) reset."""
        from torchrl.envs import TensorDictPrimer

        n_agents = n_agents if n_agents is not None else self.n_agents
        if n_agents is None:
            raise ValueError(
                f"DirichletMeanAction(group={self.group!r}) needs n_agents to build its primer: "
                "pass n_agents= to the constructor or to make_primer"
            )
        spec = Unbounded(shape=(n_agents, self.n_actions))
        return TensorDictPrimer(
            Composite({self.group: Composite(dirichlet_counts=spec, shape=(n_agents,))}),
            expand_specs=True,
            reset_key=reset_key,
        )

    def make_tensordict_primer(self) -> TensorDictPrimer:
        """torchrl's hook for modules with carried state: :meth:`make_primer` of the
        constructor's ``n_agents``."""
        return self.make_primer()
