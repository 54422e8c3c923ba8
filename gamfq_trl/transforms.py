"""TorchRL transforms that add what the mean-field modules read to any multi-agent env.

The modules of :mod:`gamfq_trl.modules` read, per agent group ``g`` (``docs/data_layout.md``):

* ``(g, "neighbor_index")`` int64 ``[*B, n, K]`` / ``(g, "neighbor_mask")`` bool
  ``[*B, n, K]``: who each agent averages over and exchanges messages with;
* ``(g, "prev_action")`` float ``[*B, n, A]``: the one-hot of each agent's previous action;
* ``(g, "view")`` float ``[*B, n, C, H, W]``: a grid observation in channels-first layout,
  for :class:`~gamfq_trl.modules.ObservationEncoder`'s conv encoder.

:class:`~gamfq_trl.envs.MAgentBatchedEnv` writes them itself (with numba kernels). For any
other env, e.g. torchrl's ``PettingZooWrapper`` over a stock MAgent2 env, these transforms add
them:

* :class:`NeighborhoodTransform`: the ``K`` nearest alive agents within Manhattan distance
  ``< R`` from a per-agent position key (:func:`neighbors_within_radius`, the same rule as the
  batched env);
* :class:`MAgentMinimapPosition`: that position key, decoded from the two position channels
  a MAgent2 env appends to its view grid with ``minimap_mode=True``;
* :class:`PreviousActionOneHot`: the previous action one-hot, zeros at reset and for agents
  that were dead;
* :class:`GridToCHW`: the ``[.., H, W, C]`` grid as ``[.., C, H, W]`` under a new key;
* :func:`mean_field_transforms`: all of them for a ``PettingZooWrapper`` over MAgent2.

**Neighbour rule and padding.** For an alive agent ``j`` the neighbours are the other alive
agents ``i`` of the pool (its own group, or every group with ``neighborhood="all"``) with
``|x_i - x_j| + |y_i - y_j| < R``, nearest first, ties broken by pool index, at most ``K``.
Unused slots hold **the agent's own index** in the pool with ``neighbor_mask`` False (so every
index is a valid row, ``0 <= index < n_pool``); dead agents have no neighbours. Padding with
``-1`` or ``n_pool`` is an error for the modules.

Example:
    >>> import torch
    >>> from tensordict import TensorDict
    >>> t = NeighborhoodTransform(radius=3, max_neighbors=2, groups=["red"])
    >>> td = TensorDict({"red": {
    ...     "position": torch.tensor([[0, 0], [1, 0], [0, 2], [9, 9]]),
    ...     "mask": torch.tensor([True, True, True, True])}}, [])
    >>> out = t(td)
    >>> out["red", "neighbor_index"]
    tensor([[1, 2],
            [0, 1],
            [0, 2],
            [3, 3]])
    >>> out["red", "neighbor_mask"]  # (1, 0) and (0, 2) are 3 apart: not within R = 3
    tensor([[ True,  True],
            [ True, False],
            [ True, False],
            [False, False]])
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.data import Binary, Bounded, Composite
from torchrl.envs import Compose, PermuteTransform, Transform

__all__ = [
    "GridToCHW",
    "MAgentMinimapPosition",
    "NeighborhoodTransform",
    "PreviousActionOneHot",
    "mean_field_transforms",
    "n_actions_of",
    "neighbors_within_radius",
]

_NEIGHBORHOODS = ("team", "all")


def _positive_int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{name}={value!r} must be an int >= 1")
    return value


def neighbors_within_radius(
    position: torch.Tensor,
    alive: torch.Tensor,
    radius: float,
    max_neighbors: int,
    *,
    pool_position: torch.Tensor | None = None,
    pool_alive: torch.Tensor | None = None,
    offset: int = 0,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The ``K`` nearest alive agents within Manhattan distance ``< radius`` of each agent.

    Args:
        position: ``[*B, n, 2]`` integer grid positions of the agents whose neighbours are
            computed (any value for dead agents).
        alive: ``[*B, n]`` bool.
        radius: ``R``; neighbours satisfy ``|dx| + |dy| < R``.
        max_neighbors: ``K >= 1`` slots per agent.
        pool_position, pool_alive: ``[*B, m, 2]`` / ``[*B, m]`` of the agents the indices
            point into (default: ``position`` / ``alive`` themselves).
        offset: the pool index of agent 0 of ``position`` (so agent ``l`` is pool entry
            ``offset + l`` and is never its own neighbour).

    Returns:
        ``(index, mask)``, int64 / bool ``[*B, n, K]``: pool indices nearest first (ties by
        index); unused slots hold the agent's own pool index with ``mask`` False.

    Example:
        >>> pos = torch.tensor([[0, 0], [0, 1], [5, 5]])
        >>> idx, mask = neighbors_within_radius(pos, torch.ones(3, dtype=torch.bool), 2, 3)
        >>> idx.tolist(), mask.tolist()
        ([[1, 0, 0], [0, 1, 1], [2, 2, 2]], [[True, False, False], [True, False, False], [False, False, False]])
    """
    k = _positive_int("max_neighbors", max_neighbors)
    pool_position = position if pool_position is None else pool_position
    pool_alive = alive if pool_alive is None else pool_alive
    n, m = position.shape[-2], pool_position.shape[-2]
    if not 0 <= offset <= m - n:
        raise ValueError(f"offset={offset} does not fit {n} agents into a pool of {m}")
    device = position.device
    pos = position.long()
    pool = pool_position.long()
    dist = (pos.unsqueeze(-2) - pool.unsqueeze(-3)).abs().sum(-1)  # [*B, n, m]
    own = torch.arange(offset, offset + n, device=device)
    cols = torch.arange(m, device=device)
    ok = alive.unsqueeze(-1) & pool_alive.unsqueeze(-2) & (own[:, None] != cols[None, :])
    ok = ok & (dist < radius)
    big = torch.iinfo(torch.int64).max
    key = torch.where(ok, dist * m + cols, big)  # unique per column: sorting is deterministic
    key = key.sort(-1).values[..., : min(k, m)]
    mask = key != big
    own_slot = own.view(n, 1).expand(*key.shape)
    index = torch.where(mask, key % m, own_slot)
    if k > m:  # more slots than agents: pad
        pad = (*key.shape[:-1], k - m)
        index = torch.cat([index, own.view(n, 1).expand(pad)], -1)
        mask = torch.cat([mask, mask.new_zeros(pad)], -1)
    return index, mask


class _KeyAdder(Transform):
    """A stateless transform that computes new keys from the current step's data: the same
    ``_add`` on every step's next tensordict, on resets, and on a tensordict passed
    directly (e.g. stored data)."""

    def _add(self, td: TensorDictBase) -> TensorDictBase:
        raise NotImplementedError

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._add(next_tensordict)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase):
        return self._add(tensordict_reset)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Add the keys to ``tensordict`` in place."""
        return self._add(tensordict)


class NeighborhoodTransform(_KeyAdder):
    """Add ``(g, "neighbor_index")`` / ``(g, "neighbor_mask")`` ``[*B, n, K]`` per group.

    Computed at every reset and step from ``(g, position_key)`` (``[*B, n, 2]`` integer grid
    positions) and ``(g, mask_key)`` (``[*B, n]`` alive) by :func:`neighbors_within_radius`:
    the ``K`` nearest other alive agents within Manhattan distance ``< R``, nearest first, ties
    by index; unused slots hold the agent's own index with the mask False (see the module
    docstring). This is the rule of :class:`~gamfq_trl.envs.MAgentBatchedEnv`, which computes
    the same sets in numba (``tests/test_transforms.py`` checks that they agree).

    Args:
        radius: ``R`` for every group, or ``{group: R}``.
        max_neighbors: ``K >= 1`` slots per agent.
        groups: the agent groups (e.g. ``list(env.group_map)``).
        neighborhood: ``"team"`` (default): indices into the agent's own group;
            ``"all"``: into the concatenation of all ``groups`` in the given order.
        position_key, mask_key: leaf names read under each group.
        index_key, neighbor_mask_key: leaf names written under each group.

    Example:
        >>> from tensordict import TensorDict
        >>> t = NeighborhoodTransform(2, 4, groups=["red", "blue"], neighborhood="all")
        >>> td = TensorDict({
        ...     "red": {"position": torch.tensor([[0, 0]]), "mask": torch.tensor([True])},
        ...     "blue": {"position": torch.tensor([[0, 1]]), "mask": torch.tensor([True])}}, [])
        >>> t(td)["blue", "neighbor_index"]  # red_0 is entry 0 of [red..., blue...]
        tensor([[0, 1, 1, 1]])
    """

    def __init__(
        self,
        radius: float | Mapping[str, float],
        max_neighbors: int,
        *,
        groups: Sequence[str],
        neighborhood: str = "team",
        position_key: str = "position",
        mask_key: str = "mask",
        index_key: str = "neighbor_index",
        neighbor_mask_key: str = "neighbor_mask",
    ) -> None:
        groups = list(groups)
        if not groups:
            raise ValueError("NeighborhoodTransform needs at least one group")
        if neighborhood not in _NEIGHBORHOODS:
            raise ValueError(f"neighborhood={neighborhood!r} is not one of {_NEIGHBORHOODS}")
        radii = dict(radius) if isinstance(radius, Mapping) else dict.fromkeys(groups, radius)
        missing = [g for g in groups if g not in radii]
        if missing:
            raise ValueError(f"no radius for group(s) {missing}")
        for g in groups:
            r = radii[g]
            if isinstance(r, bool) or not isinstance(r, (int, float)) or not r > 0:
                raise ValueError(f"radius={r!r} of group {g!r} must be a number > 0")
        self.max_neighbors = _positive_int("max_neighbors", max_neighbors)
        self.groups = groups
        self.radius = {g: radii[g] for g in groups}
        self.neighborhood = neighborhood
        self.position_key, self.mask_key = position_key, mask_key
        self.index_key, self.neighbor_mask_key = index_key, neighbor_mask_key
        super().__init__(
            in_keys=[(g, k) for g in groups for k in (position_key, mask_key)],
            out_keys=[(g, k) for g in groups for k in (index_key, neighbor_mask_key)],
        )

    def _add(self, td: TensorDictBase) -> TensorDictBase:
        pos = {g: td.get((g, self.position_key)) for g in self.groups}
        alive = {g: td.get((g, self.mask_key)) for g in self.groups}
        for g in self.groups:
            if pos[g] is None or alive[g] is None:
                key = (g, self.position_key) if pos[g] is None else (g, self.mask_key)
                raise ValueError(f"NeighborhoodTransform: {key} is missing from the tensordict")
        if self.neighborhood == "all":
            pool_pos = torch.cat([pos[g] for g in self.groups], -2)
            pool_alive = torch.cat([alive[g] for g in self.groups], -1)
        offset = 0
        for g in self.groups:
            kwargs = {}
            if self.neighborhood == "all":
                kwargs = {"pool_position": pool_pos, "pool_alive": pool_alive, "offset": offset}
            index, mask = neighbors_within_radius(
                pos[g], alive[g], self.radius[g], self.max_neighbors, **kwargs
            )
            td.set((g, self.index_key), index)
            td.set((g, self.neighbor_mask_key), mask)
            offset += pos[g].shape[-2]
        return td

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        """The input spec with the entries this transform writes added."""
        sizes = {g: observation_spec[g].shape[-1] for g in self.groups}
        pool = sum(sizes.values()) if self.neighborhood == "all" else None
        for g in self.groups:
            sub = observation_spec[g]
            shape = (*sub.shape, self.max_neighbors)
            high = (pool if pool is not None else sizes[g]) - 1
            sub[self.index_key] = Bounded(
                low=0, high=high, shape=shape, dtype=torch.int64, device=sub.device
            )
            sub[self.neighbor_mask_key] = Binary(
                n=self.max_neighbors, shape=shape, dtype=torch.bool, device=sub.device
            )
        return observation_spec


class MAgentMinimapPosition(_KeyAdder):
    """Add ``(g, "position")`` int64 ``[*B, n, 2]``, the agents' grid ``(x, y)`` decoded from a
    MAgent2 observation made with ``minimap_mode=True``.

    In that mode MAgent2 appends the agent's position divided by the map size as the last two
    channels of its ``[H, W, C]`` view grid (``magent2.environments.*.parallel_env(...,
    minimap_mode=True)``); this reads them at cell ``(0, 0)`` and rounds. Dead agents
    (``(g, "mask")`` False) get ``-1``, as in :class:`~gamfq_trl.envs.MAgentBatchedEnv`.

    Args:
        map_size: the MAgent2 ``map_size``.
        groups: the agent groups.
        observation_key, mask_key: leaf names read under each group.
        position_key: leaf name written under each group.

    Example:
        >>> from tensordict import TensorDict
        >>> obs = torch.zeros(2, 13, 13, 9)
        >>> obs[..., -2:] = torch.tensor([[2 / 15, 4 / 15], [7 / 15, 1 / 15]]).view(2, 1, 1, 2)
        >>> td = TensorDict({"red": {"observation": obs, "mask": torch.tensor([True, False])}}, [])
        >>> MAgentMinimapPosition(15, groups=["red"])(td)["red", "position"]
        tensor([[ 2,  4],
                [-1, -1]])
    """

    def __init__(
        self,
        map_size: int,
        *,
        groups: Sequence[str],
        observation_key: str = "observation",
        mask_key: str = "mask",
        position_key: str = "position",
    ) -> None:
        self.map_size = _positive_int("map_size", map_size)
        self.groups = list(groups)
        self.observation_key, self.mask_key, self.position_key = (
            observation_key,
            mask_key,
            position_key,
        )
        super().__init__(
            in_keys=[(g, k) for g in self.groups for k in (observation_key, mask_key)],
            out_keys=[(g, position_key) for g in self.groups],
        )

    def _add(self, td: TensorDictBase) -> TensorDictBase:
        for g in self.groups:
            obs = td.get((g, self.observation_key))
            alive = td.get((g, self.mask_key))
            if obs is None or alive is None:
                key = (g, self.observation_key) if obs is None else (g, self.mask_key)
                raise ValueError(
                    f"MAgentMinimapPosition: {key} is missing (wrap the env with "
                    "PettingZooWrapper(..., use_mask=True))"
                )
            pos = (obs[..., 0, 0, -2:] * self.map_size).round().long()
            td.set((g, self.position_key), torch.where(alive.unsqueeze(-1), pos, -1))
        return td

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        """The input spec with the entries this transform writes added."""
        for g in self.groups:
            sub = observation_spec[g]
            if sub[self.observation_key].shape[-1] < 2:
                raise ValueError(f"({g!r}, {self.observation_key!r}) has no position channels")
            sub[self.position_key] = Bounded(
                low=-1,
                high=self.map_size - 1,
                shape=(*sub.shape, 2),
                dtype=torch.int64,
                device=sub.device,
            )
        return observation_spec


class PreviousActionOneHot(Transform):
    """Add ``(g, "prev_action")`` float ``[*B, n, A]``: the one-hot of the action each agent
    took at the previous step; zeros at reset and for agents that were dead when acting
    (``(g, "mask")`` False). Integer actions are one-hot encoded, one-hot actions copied.

    Partial resets (batched envs) need nothing here: torchrl keeps the non-reset worlds'
    entries from before the reset.

    Args:
        n_actions: ``{group: number of discrete actions}`` (see :func:`n_actions_of`).
        action_key, mask_key: leaf names read under each group (at the step the agent acted).
        prev_action_key: leaf name written under each group.

    Example:
        >>> from tensordict import TensorDict
        >>> t = PreviousActionOneHot({"red": 3})
        >>> td = TensorDict({"red": {"action": torch.tensor([2, 0]),
        ...     "mask": torch.tensor([True, False])}}, [])
        >>> t._step(td, TensorDict({"red": {}}, []))["red", "prev_action"]
        tensor([[0., 0., 1.],
                [0., 0., 0.]])
    """

    def __init__(
        self,
        n_actions: Mapping[str, int],
        *,
        action_key: str = "action",
        mask_key: str = "mask",
        prev_action_key: str = "prev_action",
    ) -> None:
        self.n_actions = {g: _positive_int(f"n_actions[{g!r}]", a) for g, a in n_actions.items()}
        self.action_key, self.mask_key, self.prev_action_key = (
            action_key,
            mask_key,
            prev_action_key,
        )
        super().__init__(
            in_keys=[(g, k) for g in self.n_actions for k in (action_key, mask_key)],
            out_keys=[(g, prev_action_key) for g in self.n_actions],
        )

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase):
        for g, a in self.n_actions.items():
            alive = tensordict_reset.get((g, self.mask_key))
            if alive is None:
                raise ValueError(
                    f"PreviousActionOneHot: {(g, self.mask_key)} is missing (wrap the env with "
                    "PettingZooWrapper(..., use_mask=True))"
                )
            tensordict_reset.set(
                (g, self.prev_action_key), torch.zeros(*alive.shape, a, device=alive.device)
            )
        return tensordict_reset

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase):
        for g, a in self.n_actions.items():
            action = tensordict.get((g, self.action_key))
            acted = tensordict.get((g, self.mask_key))
            if action is None or acted is None:
                key = (g, self.action_key) if action is None else (g, self.mask_key)
                raise ValueError(f"PreviousActionOneHot: {key} is missing from the tensordict")
            if action.shape == (*acted.shape, a):
                one_hot = action.float()  # already one-hot (a OneHot action spec)
            else:
                one_hot = torch.nn.functional.one_hot(action.long(), a).float()
            next_tensordict.set((g, self.prev_action_key), one_hot * acted.unsqueeze(-1))
        return next_tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        """The input spec with the entries this transform writes added."""
        for g, a in self.n_actions.items():
            sub = observation_spec[g]
            sub[self.prev_action_key] = Bounded(
                low=0.0, high=1.0, shape=(*sub.shape, a), dtype=torch.float32, device=sub.device
            )
        return observation_spec


class GridToCHW(PermuteTransform):
    """Write each group's ``[*B, n, H, W, C]`` grid observation as ``[*B, n, C, H, W]`` under a
    new key (default ``(g, "observation")`` -> ``(g, "view")``; the original stays), the
    layout :class:`~gamfq_trl.modules.ObservationEncoder` reads with ``view_shape=(C, H, W)``.

    Args:
        groups: the agent groups.
        in_key, out_key: leaf names under each group.

    Example:
        >>> from tensordict import TensorDict
        >>> td = TensorDict({"red": {"observation": torch.zeros(4, 13, 13, 5)}}, [])
        >>> GridToCHW(["red"])(td)["red", "view"].shape
        torch.Size([4, 5, 13, 13])
    """

    def __init__(
        self, groups: Sequence[str], *, in_key: str = "observation", out_key: str = "view"
    ) -> None:
        groups = list(groups)
        super().__init__(
            (-1, -3, -2),
            in_keys=[(g, in_key) for g in groups],
            out_keys=[(g, out_key) for g in groups],
        )


def n_actions_of(env: Any) -> dict[str, int]:
    """``{group: number of discrete actions}`` of a multi-group env (``env.group_map``), from
    its action spec.

    Example:
        >>> from gamfq_trl.envs import make_env
        >>> n_actions_of(make_env("battle", num_envs=1, n_red=2, n_blue=2, map_size=12))
        {'red': 21, 'blue': 21}
    """
    groups = getattr(env, "group_map", None) or {g: None for g in env.group_names}
    out = {}
    for g in groups:
        spec = env.full_action_spec[g, "action"]
        out[g] = int(spec.space.n)
    return out


def mean_field_transforms(
    env: Any,
    *,
    radius: float | Mapping[str, float],
    max_neighbors: int,
    map_size: int,
    neighborhood: str = "team",
    view: bool = True,
) -> Compose:
    """Every input the mean-field modules need, for a ``PettingZooWrapper(..., use_mask=True)``
    over a MAgent2 env made with ``minimap_mode=True``: positions from the minimap channels,
    the radius-``R`` neighbourhood, the previous-action one-hot and (``view``) the grid in CHW.

    Args:
        env: the wrapped env (its ``group_map`` and action spec are read).
        radius, max_neighbors, neighborhood: as in :class:`NeighborhoodTransform`.
        map_size: the MAgent2 ``map_size``.
        view: add ``(g, "view")`` with :class:`GridToCHW`.

    Example:
        >>> from magent2.environments import battle_v4
        >>> from torchrl.envs import PettingZooWrapper, TransformedEnv
        >>> pz = battle_v4.parallel_env(map_size=15, max_cycles=5, minimap_mode=True)
        >>> base = PettingZooWrapper(pz, use_mask=True, done_on_any=False)
        >>> env = TransformedEnv(base, mean_field_transforms(
        ...     base, radius=6, max_neighbors=4, map_size=15))
        >>> td = env.reset()
        >>> td["red", "neighbor_index"].shape, td["red", "view"].shape
        (torch.Size([3, 4]), torch.Size([3, 9, 13, 13]))
    """
    groups = list(env.group_map)
    transforms: list[Transform] = [
        MAgentMinimapPosition(map_size, groups=groups),
        NeighborhoodTransform(radius, max_neighbors, groups=groups, neighborhood=neighborhood),
        PreviousActionOneHot(n_actions_of(env)),
    ]
    if view:
        transforms.append(GridToCHW(groups))
    return Compose(*transforms)
