"""What the group losses share: per-group keys, in_keys, and running the network."""

from __future__ import annotations

from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey
from torchrl.envs.utils import ExplorationType
from torchrl.objectives import LossModule


class GroupLoss(LossModule):
    """Base of the losses of one agent group: a network re-run on sampled transitions.

    Subclasses name their functional network with ``network_attr`` and declare an
    ``_AcceptedKeys`` dataclass whose defaults are ``("agents", <leaf>)``.
    """

    network_attr: str = "network"
    # LossModule runs forward under set_exploration_type(DETERMINISTIC) by default, which
    # would take the hard attention's argmax branch and cut the gradient to the GAT: group
    # losses sample (straight-through Gumbel, Dirichlet draws) as when acting.
    deterministic_sampling_mode = ExplorationType.RANDOM

    def _set_group_keys(self, group: str) -> None:
        """Put every accepted key under ``group`` (``("agents", "x")`` -> ``(group, "x")``)."""
        fields = self.default_keys.__dataclass_fields__
        self.set_keys(**{f: (group, getattr(self.default_keys, f)[-1]) for f in fields})

    def _forward_value_estimator_keys(self, **kwargs) -> None:
        pass  # targets are computed in forward, not by a torchrl value estimator

    @property
    def in_keys(self) -> list[NestedKey]:
        """The transition entries the loss reads: action, alive mask, next reward and
        termination, and the network's inputs on ``s`` and ``s'``."""
        network = getattr(self, self.network_attr)
        keys = [self.tensor_keys.action, self.tensor_keys.mask]
        keys += [("next", self.tensor_keys.reward), ("next", self.tensor_keys.terminated)]
        keys += list(network.in_keys) + [("next", k) for k in network.in_keys]
        return list(dict.fromkeys(keys))

    def _run_network(
        self,
        td: TensorDictBase,
        params: TensorDictBase,
        part: TensorDictModuleBase | None = None,
    ) -> TensorDictBase:
        """The network's outputs on ``td`` with ``params`` (written into a shallow copy:
        ``td`` itself is left as it was).

        ``part``: run this module instead of the whole network, with the network's ``params``
        loaded; it must be made of the network's own sub-modules (e.g. the network without its
        mean-action module, :func:`~gamfq_trl.objectives.mean_field_dqn.network_given`)."""
        td = td.copy()
        network = getattr(self, self.network_attr)
        with params.to_module(network, preserve_module_state=False):
            (network if part is None else part)(td)
        return td
