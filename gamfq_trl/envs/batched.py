"""A fast batched TorchRL env over MAgent2 ``GridWorld``s (layout: ``docs/data_layout.md``).

Why not torchrl's ``PettingZooWrapper``: over MAgent2 it runs ~40x slower than the plain
PettingZoo loop (NOTES section 5), because it goes through per-agent dicts and builds and
clones a per-agent observation spec on every step. This env instead drives ``num_envs``
engines through their batched numpy arrays (``get_pos``, ``get_observation``, ...), keeps
every agent in a fixed slot for the whole episode (dead agents stay with ``mask`` False),
computes the neighbourhoods and features with numba kernels (``features.py``) straight into
the fresh output arrays, and builds the output TensorDict without touching the specs at step
time.
"""

from __future__ import annotations

import copy
import ctypes
from typing import Any

import magent2
import numpy as np
import torch
from magent2.c_lib import _LIB
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from .features import SLOT_ORDERS, absorb_group, advance, fill_group, slot_ranks
from .render import render_world
from .tasks import TaskConfig, make_task

__all__ = ["MAgentBatchedEnv", "make_env", "OWN_FEATURES", "SLOT_FEATURES"]

#: names of the leading observation columns (then the last action one-hot, then the reward)
OWN_FEATURES = ("hp", "x", "y")
#: names of the columns of each of the K neighbour slots that follow
SLOT_FEATURES = ("present", "teammate", "enemy", "food", "hp", "dx", "dy")
#: this env's per-world state arrays (besides the slot tables and views)
_WORLD_ARRAYS = ("_pos", "_alive", "_hp", "_prev", "_last_rew", "_t")
_ROOT_SKIP = frozenset({"next", "done", "terminated", "truncated", "_reset"})
_GROUP_SKIP = frozenset({"done", "terminated", "truncated", "_reset", "reward"})
_FLOAT_P, _INT_P, _BOOL_P = (
    ctypes.POINTER(ctypes.c_float),
    ctypes.POINTER(ctypes.c_int32),
    ctypes.POINTER(ctypes.c_bool),
)


def fill_empty_minimaps(view: np.ndarray, pos: np.ndarray, map_size: int) -> np.ndarray:
    """Give the minimap channel of an empty group the value MAgent2 means, in place.

    With ``minimap_mode`` MAgent2 (0.3.4, ``GridWorld::get_observation``) adds to every
    group's presence and hp channels a coarse density map of that group over the whole map:
    its agents per coarse cell divided by its agent count, plus 1 at the observer's own cell.
    The count is the group's current size, and once a group is empty (Battle-Gathering after
    the last food is eaten) that is ``0 / 0``: the channel is NaN in every cell of every
    observer's view (the engine computes a ``max(size, 1)`` for this but never uses it),
    and a NaN input makes every Q value NaN. This writes what that guard gives: 0 everywhere
    and 1 at the observer's own coarse cell. Channels of non-empty groups are left as they
    are (bit for bit).

    Args:
        view: ``[n, H, W, C]`` engine view grids, ``C = 1 + 3 * groups`` (wall, then
            presence, hp and minimap of each group); modified in place.
        pos: ``[n, 2]`` engine ``(x, y)`` positions of the observers.
        map_size: the engine's map width and height.

    Returns:
        ``view``.

    Example:
        >>> view = np.zeros((1, 13, 13, 7), dtype=np.float32)
        >>> view[..., 6] = np.nan  # the second group is empty
        >>> out = fill_empty_minimaps(view, np.array([[27, 0]]), 28)
        >>> bool(np.isfinite(out).all()), float(out[0, 0, 9, 6]), float(out[..., 6].sum())
        (True, 1.0, 1.0)
    """
    chans = np.arange(3, view.shape[-1], 3)  # the minimap channel of each group
    # an empty group's channel is NaN in every cell: one cell per observer tells
    empty = chans[np.isnan(view[:, 0, 0, chans]).any(0)]
    if empty.size == 0:
        return view
    _, h, w, _ = view.shape
    y = pos[:, 1] // ((map_size + h - 1) // h)  # the engine's scale: ceil(map / view)
    x = pos[:, 0] // ((map_size + w - 1) // w)
    for c in empty:
        view[..., c] = 0.0
        view[np.arange(len(view)), y, x, c] = 1.0
    return view


def view_channel_order(group: int, n_engine_groups: int, channels: int) -> np.ndarray | None:
    """The channel permutation that puts one observer group's view grid in the order
    ``wall, own group, the other agent groups in group order, food`` (``None``: the engine's
    order already is).

    MAgent2 (0.3.4) lays out the view of engine group ``i`` as the wall channel, then one block
    per engine group in *cyclic* order ``i, i + 1, ..., i - 1`` (measured: the blue team of
    Battle-Gathering sees ``blue, food, red``, the red team ``red, blue, food``). With two
    groups that is the same order for both, but with food it is not, and one network shared by
    both teams would read the enemy where the other team's inputs hold the food.

    Args:
        group: the observer's engine group index.
        n_engine_groups: engine groups, agent groups first, food (if any) last.
        channels: the view's channel count, ``1 + n_engine_groups * per_group``.

    Example:
        >>> view_channel_order(1, 3, 7).tolist()  # blue of Battle-Gathering, no minimap
        [0, 1, 2, 5, 6, 3, 4]
        >>> view_channel_order(1, 2, 7) is None  # battle: already canonical
        True
    """
    per = (channels - 1) // n_engine_groups
    if per * n_engine_groups + 1 != channels:
        raise ValueError(
            f"a view of {channels} channels does not split into {n_engine_groups} groups"
        )
    canonical = [group] + [j for j in range(n_engine_groups) if j != group]
    cyclic = [(group + k) % n_engine_groups for k in range(n_engine_groups)]
    if canonical == cyclic:
        return None
    blocks = [cyclic.index(j) for j in canonical]
    return np.array([0] + [1 + b * per + c for b in blocks for c in range(per)])


class _GroupIO:
    """Preallocated engine buffers of one engine group of one world, with their ctypes
    pointers, so a step calls MAgent2's C functions directly (what ``GridWorld.get_pos``,
    ``get_observation``, ... do, minus their per-call ``get_num`` and allocations)."""

    def __init__(self, world: Any, handle: Any, n: int) -> None:
        n = max(n, 1)
        self.handle = handle
        self.view = np.empty((n, *world.view_space[handle.value]), dtype=np.float32)
        self.feat = np.empty((n, *world.feature_space[handle.value]), dtype=np.float32)
        self.obs_p = (_FLOAT_P * 2)()
        self.obs_p[0] = self.view.ctypes.data_as(_FLOAT_P)
        self.obs_p[1] = self.feat.ctypes.data_as(_FLOAT_P)
        self.act = np.empty(n, dtype=np.int32)
        self.act_p = self.act.ctypes.data_as(_INT_P)
        self.rew = np.empty(n, dtype=np.float32)
        self.rew_p = self.rew.ctypes.data_as(_FLOAT_P)
        self.alive = np.empty(n, dtype=bool)
        self.alive_p = self.alive.ctypes.data_as(_BOOL_P)
        self.pos = np.empty((n, 2), dtype=np.int32)
        self.pos_p = self.pos.ctypes.data_as(_INT_P)
        c0, c1 = self.view.shape[1] // 2, self.view.shape[2] // 2
        # own-group hp channel at the view centre, as a strided view of the buffer
        self.hp = self.view[:, c0, c1, 2]


class MAgentBatchedEnv(EnvBase):
    """``num_envs`` MAgent2 worlds of one task as a multi-group TorchRL env.

    Per group ``g`` the tensordict holds ``(g, "observation")`` ``[B, n, obs_dim]``,
    ``(g, "mask")``, ``(g, "prev_action")``, ``(g, "neighbor_index")``,
    ``(g, "neighbor_mask")``, ``(g, "position")`` (and ``(g, "view")`` if ``view_grid``),
    plus ``("next", g, "reward" | "terminated" | "truncated" | "done")``; see
    ``docs/data_layout.md``.

    Attributes:
        task: the validated :class:`~gamfq_trl.envs.tasks.TaskConfig`.
        group_names: agent groups, in order.
        n_agents, n_actions, obs_dim: dicts keyed by group.
        obs_layout: dict of column name -> slice of the observation (same for all groups).
    """

    def __init__(self, task: TaskConfig, device: str | torch.device = "cpu") -> None:
        B = task.num_envs
        super().__init__(device=device, batch_size=torch.Size([B]))
        self.task = task
        self.group_names = tuple(task.groups)
        self.num_envs = B
        self._K = task.max_neighbors
        seed = task.seed if task.seed is not None else int(np.random.SeedSequence().entropy % 2**31)
        self._worlds = [
            magent2.GridWorld(task.build_config(seed + b), map_size=task.map_size) for b in range(B)
        ]
        w0 = self._worlds[0]
        handles = w0.get_handles()
        # handles are plain group numbers, identical in every world
        self._handles = list(handles)
        G = len(self.group_names)
        self._G = G
        self.n_agents = dict(task.group_sizes())
        self.n_actions = {
            g: int(w0.get_action_space(handles[i])[0]) for i, g in enumerate(self.group_names)
        }
        self.radius = {g: task.group_radius(g) for g in self.group_names}
        sizes = [self.n_agents[g] for g in self.group_names]
        self._off = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        self._N = int(self._off[-1])
        self._n_food = task.n_food if task.has_food else 0
        self._M = self._N + self._n_food
        # team id per entity column: groups 0..G-1, food G
        self._team = np.concatenate(
            [np.full(n, i) for i, n in enumerate(sizes)] + [np.full(self._n_food, G)]
        ).astype(np.int64)
        self.slot_order = {g: task.slot_order for g in self.group_names}
        self._set_ranks()
        self._view_shape = {
            g: tuple(int(v) for v in w0.get_view_space(handles[i]))
            for i, g in enumerate(self.group_names)
        }
        self._hp_chan = 2  # view channels: wall, own-group presence, own-group hp, others...
        n_engine = G + (1 if self._n_food else 0)
        self._view_order = {
            g: view_channel_order(i, n_engine, self._view_shape[g][-1])
            for i, g in enumerate(self.group_names)
        }
        A_max = max(self.n_actions.values())
        self._D = 4 + A_max + len(SLOT_FEATURES) * self._K
        self._A = A_max
        self._A_min = min(self.n_actions.values())
        self.obs_layout = {
            "hp": slice(0, 1),
            "position": slice(1, 3),
            "prev_action": slice(3, 3 + A_max),
            "last_reward": slice(3 + A_max, 4 + A_max),
            "neighbors": slice(4 + A_max, 4 + A_max + len(SLOT_FEATURES) * self._K),
        }
        self.obs_dim = dict.fromkeys(self.group_names, 4 + A_max + len(SLOT_FEATURES) * self._K)
        self._rngs: list[np.random.Generator] = []
        # per world: its generator's state before the last reset and the engine-order actions
        # since (what get_world_state needs to rebuild the engine, which cannot be saved)
        self._reset_rng: list[dict | None] = [None] * B
        self._history: list[list[list[np.ndarray | None]]] = [[] for _ in range(B)]
        self._order_seed = np.zeros(B, dtype=np.int64)  # action_order="random", per world
        self._set_seed(seed)
        self._alloc_state()
        self._games = [w.game for w in self._worlds]
        counts = [*sizes, self._n_food] if self._n_food else sizes
        self._io = [
            [_GroupIO(w, h, n) for h, n in zip(w.get_handles(), counts)] for w in self._worlds
        ]
        self._done_c = ctypes.c_int32()
        self._done_ref = ctypes.byref(self._done_c)
        self._precompute()
        self._make_specs()
        self._group_set = frozenset(self.group_names)
        self._from_next = {
            g: (*self.observation_spec[g].keys(), "done", "terminated", "truncated")
            for g in self.group_names
        }

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        B, K = self.num_envs, self._K
        obs, act, rew, done = {}, {}, {}, {}
        for g in self.group_names:
            n, A = self.n_agents[g], self.n_actions[g]
            leaves = {
                "observation": Unbounded((B, n, self.obs_dim[g]), dtype=torch.float32),
                "mask": Categorical(2, (B, n), dtype=torch.bool),
                "prev_action": Unbounded((B, n, A), dtype=torch.float32),
                "neighbor_index": Unbounded((B, n, K), dtype=torch.int64),
                "neighbor_mask": Binary(n=K, shape=(B, n, K), dtype=torch.bool),
                "position": Unbounded((B, n, 2), dtype=torch.int64),
            }
            if self.task.view_grid:
                H, W, C = self._view_shape[g]
                leaves["view"] = Unbounded((B, n, C, H, W), dtype=torch.float32)
            obs[g] = Composite(leaves, shape=(B, n))
            act[g] = Composite(action=Categorical(A, (B, n), dtype=torch.int64), shape=(B, n))
            rew[g] = Composite(reward=Unbounded((B, n, 1), dtype=torch.float32), shape=(B, n))
            done[g] = Composite(
                {
                    k: Categorical(2, (B, n, 1), dtype=torch.bool)
                    for k in ("done", "terminated", "truncated")
                },
                shape=(B, n),
            )
        for k in ("done", "terminated", "truncated"):
            done[k] = Categorical(2, (B, 1), dtype=torch.bool)
        self.observation_spec = Composite(obs, shape=(B,))
        self.action_spec = Composite(act, shape=(B,))
        self.reward_spec = Composite(rew, shape=(B,))
        self.done_spec = Composite(done, shape=(B,))

    # ------------------------------------------------------------------ state
    def _alloc_state(self) -> None:
        B, M, N = self.num_envs, self._M, self._N
        self._pos = np.full((B, M, 2), -1, dtype=np.int64)
        self._alive = np.zeros((B, M), dtype=bool)
        self._hp = np.zeros((B, M), dtype=np.float32)
        self._prev = np.full((B, N), -1, dtype=np.int64)
        self._last_rew = np.zeros((B, N), dtype=np.float32)
        self._t = np.zeros(B, dtype=np.int64)
        # per world, per engine group: fixed slot (column) of each engine agent, in engine order
        self._cols: list[list[np.ndarray]] = [[] for _ in range(B)]
        self._lut: list[list[np.ndarray]] = [[] for _ in range(B)]
        self._views: dict[str, np.ndarray] = {}
        if self.task.view_grid:
            for g in self.group_names:
                H, W, C = self._view_shape[g]
                self._views[g] = np.zeros((B, self.n_agents[g], C, H, W), dtype=np.float32)

    @property
    def neighborhood(self) -> str:
        """``"team"`` or ``"all"``: what ``neighbor_index`` indexes (the task's option)."""
        return self.task.neighborhood

    def _set_seed(self, seed: int | None) -> None:
        if seed is None:
            seed = int(np.random.SeedSequence().entropy % 2**31)
        self._seed = int(seed)
        self._rngs = [np.random.default_rng([self._seed, b]) for b in range(self.num_envs)]

    def _reset_world(self, b: int) -> None:
        w, rng = self._worlds[b], self._rngs[b]
        self._reset_rng[b] = rng.bit_generator.state
        self._history[b] = []
        w.set_seed(int(rng.integers(2**31 - 1)))
        w.reset()
        handles = w.get_handles()
        placement = self.task.placement(rng)
        if self.task.action_order == "random":  # drawn only in this mode: others keep their stream
            self._order_seed[b] = int(rng.integers(2**62))
        self._cols[b], self._lut[b] = [], []
        self._alive[b] = False
        self._pos[b] = -1
        self._hp[b] = 0.0
        if self.task.view_grid:
            for g in self.group_names:
                self._views[g][b] = 0.0
        for i, (h, pos) in enumerate(zip(handles, placement)):
            w.add_agents(h, method="custom", pos=pos)
            ids = w.get_agent_id(h)
            if len(ids) != len(pos):
                raise RuntimeError(f"engine placed {len(ids)} of {len(pos)} agents of group {i}")
            lut = np.full(int(ids.max()) + 1, -1, dtype=np.int64)
            col0 = self._off[i] if i < self._G else self._N
            lut[ids] = col0 + np.arange(len(ids))
            self._lut[b].append(lut)
            self._cols[b].append(lut[ids])
        # read after every group is placed, so the first views show the other groups too
        for i, h in enumerate(handles):
            self._read_group(b, i, h, self._cols[b][i])
        self._prev[b] = -1
        self._last_rew[b] = 0.0
        self._t[b] = 0

    def _read_group(self, b: int, i: int, h: Any, cols: np.ndarray) -> np.ndarray:
        """Read pos, alive and hp of engine group ``i`` into the state; return alive."""
        w = self._worlds[b]
        alive = w.get_alive(h)
        pos = w.get_pos(h)
        self._pos[b, cols] = pos
        view = w.get_observation(h)[0]
        c0, c1 = view.shape[1] // 2, view.shape[2] // 2
        self._hp[b, cols] = view[:, c0, c1, self._hp_chan]
        self._alive[b, cols] = alive
        if self.task.view_grid and i < self._G:
            self._store_view(b, i, cols, view, alive, pos)
        return alive

    def _store_view(
        self,
        b: int,
        i: int,
        cols: np.ndarray,
        view: np.ndarray,
        alive: np.ndarray,
        pos: np.ndarray,
    ) -> None:
        g = self.group_names[i]
        loc = cols - self._off[i]
        if self.task.minimap:
            fill_empty_minimaps(view, pos, self.task.map_size)
        order = self._view_order[g]
        if order is not None:  # a copy in the canonical group order (view_channel_order)
            view = view[..., order]
        # transpose copies out of the engine's reused buffer
        self._views[g][b, loc] = view.transpose(0, 3, 1, 2)
        self._views[g][b, loc[~alive]] = 0.0

    # ------------------------------------------------------------------ torchrl API
    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        reset = None
        if tensordict is not None:
            reset = tensordict.get("_reset", None)
        if reset is None:
            todo = range(self.num_envs)
        else:
            todo = np.flatnonzero(reset.reshape(self.num_envs).cpu().numpy())
        for b in todo:
            self._reset_world(int(b))
        false = torch.zeros((self.num_envs, 1), dtype=torch.bool)
        out = self._build(None)  # per-agent done flags all False
        out.update({"done": false, "terminated": false.clone(), "truncated": false.clone()})
        return out

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        B, N, G = self.num_envs, self._N, self._G
        act = torch.cat([tensordict.get((g, "action")) for g in self.group_names], -1)
        act = act.reshape(B, N).numpy()
        if act.min() < 0 or act.max() >= self._A_min:
            self._check_actions(act)
        was_alive = self._alive[:, :N].copy()
        rew = np.zeros((B, N), dtype=np.float32)  # 0 for agents dead before this step
        pos, hp, alive_all = self._pos, self._hp, self._alive
        view_grid = self.task.view_grid
        lib, done_ref = _LIB, self._done_ref
        for b in range(B):
            game, io_b, cols_b, act_b = self._games[b], self._io[b], self._cols[b], act[b]
            step_acts: list[np.ndarray | None] = [None] * G
            for i in range(G):
                cols = cols_b[i]
                if len(cols):  # _set_actions writes them into the engine's int32 buffers
                    step_acts[i] = act_b[cols].astype(np.int32)
            self._set_actions(b, game, io_b, step_acts, len(self._history[b]))
            self._history[b].append(step_acts)
            lib.env_step(game, done_ref)
            # read rewards and alive flags before clear_dead, or the death step is lost
            for i, io in enumerate(io_b):
                cols = cols_b[i]
                n = len(cols)
                if not n:
                    continue
                h = io.handle
                if i < G:
                    lib.env_get_reward(game, h, io.rew_p)
                    lib.env_get_info(game, h, b"pos", io.pos_p)
                # (food, the group after the agents, has speed 0: its positions never change)
                lib.env_get_info(game, h, b"alive", io.alive_p)
                lib.env_get_observation(game, h, io.obs_p)
                if view_grid and i < G:
                    self._store_view(b, i, cols, io.view[:n], io.alive[:n], io.pos[:n])
                # clear_dead keeps the survivors in order (verified on magent2 0.3.4), so the
                # slots of the engine's next agent list are the surviving slots
                k = absorb_group(
                    b, cols, n, io.rew, io.pos, io.alive, io.hp, i < G, rew, pos, alive_all, hp
                )
                cols_b[i] = cols[:k]
            lib.gridworld_clear_dead(game)
        wiped = np.empty(B, dtype=bool)
        trunc = np.empty(B, dtype=bool)
        advance(
            act, rew, alive_all, pos, hp, self._prev, self._last_rew, self._t,
            self.task.max_steps, self._off, wiped, trunc,
        )  # fmt: skip
        out = self._build((rew, was_alive, wiped, trunc))
        term_t = torch.from_numpy(wiped).unsqueeze(-1)
        trunc_t = torch.from_numpy(trunc).unsqueeze(-1)
        out._set_str("terminated", term_t, validated=True, inplace=False)
        out._set_str("truncated", trunc_t, validated=True, inplace=False)
        out._set_str("done", term_t | trunc_t, validated=True, inplace=False)
        return out

    def _check_actions(self, act: np.ndarray) -> None:
        """Raise a one-line error for an action outside its group's ``[0, n_actions)``."""
        for g, (lo, hi) in zip(self.group_names, zip(self._off[:-1], self._off[1:])):
            bad = act[:, lo:hi]
            bad = bad[(bad < 0) | (bad >= self.n_actions[g])]
            if bad.size:
                raise ValueError(
                    f"action={int(bad.flat[0])} of group {g!r} is not allowed; "
                    f"expected an int in [0, {self.n_actions[g]})"
                )

    # ------------------------------------------------------------------ features
    def _precompute(self) -> None:
        """Per-group constants of ``fill_group`` (recomputed when a radius changes)."""
        team_nbhd = self.task.neighborhood == "team"
        self._group_args = []
        for i, g in enumerate(self.group_names):
            lo, hi = int(self._off[i]), int(self._off[i + 1])
            R = np.float32(self.radius[g])
            self._group_args.append(
                (
                    lo, hi, i, self._G, R, np.float32(1.0) / R,
                    lo if team_nbhd else 0, hi if team_nbhd else self._N,
                )
            )  # fmt: skip
        self._inv_map = np.float32(1.0 / (self.task.map_size - 1))
        self._inv_rscale = np.float32(1.0 / self.task.reward_scale)
        self._no_step = (
            np.zeros((1, 1), np.float32),
            np.zeros((1, 1), bool),
            np.zeros(1, bool),
            np.zeros(1, bool),
        )

    def _build(self, step: tuple[np.ndarray, ...] | None) -> TensorDict:
        """Output tensordict of the current state: per group the observation leaves (see
        ``gamfq_trl.envs.features``) and its done flags; after a step (``step`` = reward,
        alive before the step, wiped and truncated worlds) also the rewards."""
        B, K, A = self.num_envs, self._K, self._A
        is_step = step is not None
        rew, was_alive, wiped, trunc = step if is_step else self._no_step
        dev, new = self.device, TensorDict._new_unsafe
        groups = {}
        for g, args in zip(self.group_names, self._group_args):
            n = self.n_agents[g]
            arrays = {
                "observation": np.empty((B, n, self._D), np.float32),
                "prev_action": np.empty((B, n, self.n_actions[g]), np.float32),
                "neighbor_index": np.empty((B, n, K), np.int64),
                "neighbor_mask": np.empty((B, n, K), bool),
                "mask": np.empty((B, n), bool),
                "position": np.empty((B, n, 2), np.int64),
                "reward": np.empty((B, n, 1), np.float32) if is_step else self._no_step[0][None],
                "terminated": np.empty((B, n, 1), bool),
                "truncated": np.empty((B, n, 1), bool),
                "done": np.empty((B, n, 1), bool),
            }
            fill_group(
                self._pos, self._alive, self._hp, self._prev, self._last_rew, self._team,
                self._rank[g], self._unrank[g], *args, A, self._inv_map, self._inv_rscale,
                is_step, rew, was_alive, wiped, trunc, *arrays.values(),
            )  # fmt: skip
            if not is_step:
                del arrays["reward"]
            leaves = {k: torch.from_numpy(v) for k, v in arrays.items()}
            if self.task.view_grid:
                leaves["view"] = torch.from_numpy(self._views[g].copy())
            groups[g] = new(leaves, batch_size=(B, n), device=dev)
        return new(groups, batch_size=self.batch_size, device=dev)

    def _step_proc_data(self, next_tensordict_out: TensorDictBase) -> TensorDictBase:
        # _build writes every reward/done leaf with its final shape: skip torchrl's
        # per-step spec walk (reshape checks + _complete_done), a large share of step time.
        return next_tensordict_out

    def _step_and_maybe_reset(
        self, tensordict: TensorDictBase
    ) -> tuple[TensorDictBase, TensorDictBase]:
        """``step`` then torchrl's ``step_mdp`` (as ``EnvBase`` calls it: rewards dropped,
        actions and other root entries kept) and ``maybe_reset``, with the ``step_mdp`` part
        written for this env's fixed key layout instead of torchrl's generic tree walk.
        tests/test_envs.py checks it against ``EnvBase``'s version, partial resets included."""
        if self._post_step_mdp_hooks is not None:  # pragma: no cover - not used by this env
            return super()._step_and_maybe_reset(tensordict)
        tensordict = self.step(tensordict)
        nxt = tensordict._get_str("next", None)
        new = TensorDict._new_unsafe
        out: dict[str, Any] = {}
        for key, val in tensordict.items():
            if key in _ROOT_SKIP:
                continue
            if key in self._group_set:
                leaves = {k: v for k, v in val.items() if k not in _GROUP_SKIP}
                nxt_g = nxt._get_str(key, None)
                for k in self._from_next[key]:
                    leaves[k] = nxt_g._get_str(k, None)
                out[key] = new(leaves, batch_size=val.batch_size, device=val.device)
            else:
                out[key] = val.copy() if isinstance(val, TensorDictBase) else val
        for k in ("done", "terminated", "truncated"):
            out[k] = nxt._get_str(k, None)
        tensordict_ = new(out, batch_size=tensordict.batch_size, device=tensordict.device)
        return tensordict, self.maybe_reset(tensordict_)

    # ------------------------------------------------------------------ extras
    def set_group_radius(self, group: str, radius: int) -> None:
        """Give ``group`` its own neighbour radius R (e.g. face-offs of runs trained with
        different ``radius``); takes effect from the next ``reset``/``step`` output.

        Raises a one-line ``ValueError`` for an unknown group or a radius that is not an
        int > 0.
        """
        if group not in self.group_names:
            raise ValueError(
                f"group={group!r} is not allowed; valid groups: {', '.join(self.group_names)}"
            )
        if isinstance(radius, bool) or not isinstance(radius, (int, np.integer)) or radius < 1:
            raise ValueError(f"radius={radius!r} is not allowed; expected an int > 0")
        self.radius[group] = int(radius)
        self._precompute()

    def set_group_slot_order(self, group: str, order: str) -> None:
        """Give ``group`` its own equal-distance order of the observation slots (face-offs of
        runs trained with different ``slot_order``; see
        :func:`gamfq_trl.envs.features.slot_ranks`); takes effect from the next output.

        Raises a one-line ``ValueError`` for an unknown group or order.
        """
        if group not in self.group_names:
            raise ValueError(
                f"group={group!r} is not allowed; valid groups: {', '.join(self.group_names)}"
            )
        if order not in SLOT_ORDERS:
            raise ValueError(f"slot_order={order!r} is not allowed; use one of {list(SLOT_ORDERS)}")
        self.slot_order[group] = order
        self._set_ranks()

    def _set_ranks(self) -> None:
        sizes = [self.n_agents[g] for g in self.group_names]
        self._rank, self._unrank = {}, {}
        for i, g in enumerate(self.group_names):
            rank, unrank = slot_ranks(sizes, self._n_food, self.slot_order[g])
            self._rank[g], self._unrank[g] = rank[i].copy(), unrank[i].copy()

    def render_frame(self, world: int = 0) -> np.ndarray:
        """An rgb_array frame (H, W, 3) uint8 of one world (MAgent2's pygame renderer)."""
        if not hasattr(self, "_renderers"):
            self._renderers: dict[int, Any] = {}
        return render_world(self._worlds[world], self.task.map_size, self._renderers, world)

    def get_world_state(self) -> dict[str, Any]:
        """Everything the worlds' future depends on, as plain arrays (for checkpoints).

        MAgent2 cannot serialise an engine, so each world is stored as its generator's state
        before its last reset plus the engine-order actions since; :meth:`set_world_state`
        resets from that state and replays the actions (the engine is deterministic given
        its seed and actions), then restores this env's own arrays.
        """
        return copy.deepcopy(
            {
                "num_envs": self.num_envs,
                "seed": self._seed,
                "rng": [r.bit_generator.state for r in self._rngs],
                "reset_rng": self._reset_rng,
                "history": self._history,
                "arrays": {k: getattr(self, k) for k in _WORLD_ARRAYS},
                "cols": self._cols,
                "lut": self._lut,
                "views": self._views,
            }
        )

    def set_world_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`get_world_state`'s output; the next step continues exactly as the
        saved env would have. Raises ``ValueError`` when the replay does not reproduce the
        saved positions (another MAgent2 build or task config)."""
        if state["num_envs"] != self.num_envs:
            raise ValueError(
                f"world state has num_envs={state['num_envs']}, this env {self.num_envs}"
            )
        state = copy.deepcopy(state)
        for b in range(self.num_envs):
            if state["reset_rng"][b] is None:
                continue
            self._rngs[b].bit_generator.state = state["reset_rng"][b]
            self._reset_world(b)
            self._replay(b, state["history"][b])
        self._seed = state["seed"]
        for r, s in zip(self._rngs, state["rng"]):
            r.bit_generator.state = s
        self._reset_rng, self._history = state["reset_rng"], state["history"]
        for k, v in state["arrays"].items():
            getattr(self, k)[...] = v
        self._cols, self._lut = state["cols"], state["lut"]
        for g, v in state["views"].items():
            self._views[g][...] = v
        for b in range(self.num_envs):
            w = self._worlds[b]
            for h, cols in zip(w.get_handles(), self._cols[b]):
                if len(cols) and not (w.get_pos(h) == self._pos[b, cols]).all():
                    raise ValueError(
                        f"world {b}: replaying the saved actions did not reproduce the saved "
                        "positions (different MAgent2 build or task?)"
                    )

    def _replay(self, b: int, history: list[list[np.ndarray | None]]) -> None:
        """Step world ``b``'s engine through ``history`` (engine-order actions per group)."""
        game, io_b = self._games[b], self._io[b]
        for t, step_acts in enumerate(history):
            self._set_actions(b, game, io_b, step_acts, t)
            _LIB.env_step(game, self._done_ref)
            _LIB.gridworld_clear_dead(game)

    def _set_actions(
        self, b: int, game: Any, io_b: list[Any], step_acts: list[np.ndarray | None], t: int
    ) -> None:
        """Hand one world's actions to the engine, group by group. MAgent2 resolves moves in
        the order they were set (a group set first takes contested cells and is blocked by
        agents that move away after it), so ``action_order="random"`` starts with a group
        drawn per step: a hash of the world's order seed (drawn at reset, so a replay from
        the reset state redraws it) and the step number ``t``. Alternating by step parity
        would not do: the teams first meet at a fixed parity, so one team always moves first
        there (scripted against itself on battle: 32/40 for red in group order, 9/40 when
        alternating)."""
        G = len(step_acts)  # agent groups (io_b may also hold food's buffers)
        start = 0
        if self.task.action_order == "random":
            start = _mix64(int(self._order_seed[b]), t) % G
        for k in range(G):
            i = (start + k) % G
            acts = step_acts[i]
            if acts is not None:
                io = io_b[i]
                io.act[: len(acts)] = acts
                _LIB.env_set_action(game, io.handle, io.act_p)

    def state_arrays(self) -> dict[str, np.ndarray]:
        """Copies of the raw per-world state: positions, alive, hp, step counter."""
        return {
            "position": self._pos.copy(),
            "alive": self._alive.copy(),
            "hp": self._hp.copy(),
            "t": self._t.copy(),
        }


def _mix64(seed: int, t: int) -> int:
    """A 64-bit hash of ``(seed, t)`` (splitmix64's finaliser): the per-step draw of
    ``action_order="random"``, recomputable in a replay."""
    mask = (1 << 64) - 1
    h = (seed + (t + 1) * 0x9E3779B97F4A7C15) & mask
    h = ((h ^ (h >> 30)) * 0xBF58476D1CE4E5B9) & mask
    h = ((h ^ (h >> 27)) * 0x94D049BB133111EB) & mask
    return h ^ (h >> 31)


def make_env(
    task: str | TaskConfig = "battle", device: str = "cpu", **overrides: Any
) -> MAgentBatchedEnv:
    """Build the batched TorchRL env of ``task`` (``battle``, ``battle_gathering``,
    ``predator_prey``) with option ``overrides`` (see :mod:`gamfq_trl.envs.tasks`).

    Example:
        >>> env = make_env("battle", num_envs=2, seed=0)
        >>> td = env.reset()
        >>> td["red", "observation"].shape
        torch.Size([2, 25, 165])
        >>> td = env.rand_step(td)
        >>> td["next", "blue", "reward"].shape
        torch.Size([2, 25, 1])
    """
    return MAgentBatchedEnv(make_task(task, **overrides), device=device)
