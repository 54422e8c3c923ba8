"""An opponent pool for self-play: past snapshots of each group's policy, sampled as the
opponent of the other group so that a policy keeps beating earlier strategies (NOTES §7: plain
self-play drifts and at times collapses). Snapshots of other runs (``train.pool_from``, e.g.
another seed's lineage) can join them as fixed members; see :mod:`gamfq_trl.training.pool_from`."""

from __future__ import annotations

import copy
import random
from collections import deque
from typing import Any

from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase

from gamfq_trl.training.checkpoint import named_keys


class SwitchablePolicy(TensorDictModuleBase):
    """Acts with the live policy, or with a frozen snapshot while ``use_snapshot`` is set.

    The collector holds this module, so switching needs no collector rebuild. The snapshot
    copy shares the live policy's keys (and carried-state keys: an episode that straddles a
    switch hands the LSTM state from one to the other, a small inconsistency we accept).
    A snapshot explores as the live policy does now: the exploration schedule (the
    selector's temperature and epsilon, plain attributes that no ``state_dict`` carries) is
    copied from the live modules before each snapshot step. Without that the copy kept the
    schedule's start (epsilon 1.0) and every snapshot played uniformly at random.
    """

    def __init__(self, live: TensorDictModuleBase) -> None:
        super().__init__()
        self.live = live
        self.frozen = copy.deepcopy(live)
        for p in self.frozen.parameters():
            p.requires_grad_(False)
        self.in_keys = list(live.in_keys)
        self.out_keys = list(live.out_keys)
        self.use_snapshot = False
        # (live, frozen) pairs of the modules whose exploration is annealed by set_progress
        self._scheduled = [
            (a, b)
            for a, b in zip(live.modules(), self.frozen.modules(), strict=True)
            if hasattr(a, "set_progress") and hasattr(a, "epsilon")
        ]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Act with the live policy, or with the frozen snapshot (its selectors first take
        the live ones' exploration schedule) when :attr:`use_snapshot` is set."""
        if not self.use_snapshot:
            return self.live(tensordict)
        for live_mod, frozen_mod in self._scheduled:
            frozen_mod.temperature = live_mod.temperature
            frozen_mod.epsilon = live_mod.epsilon
        return self.frozen(tensordict)


class OpponentPool:
    """Keeps the last ``size`` snapshots per group and picks who plays whom per batch.

    Args:
        policies: group -> :class:`SwitchablePolicy`.
        size: snapshots kept per group.
        probability: chance that a batch is played against a snapshot (else self-play).
        rng: a seeded ``random.Random``.
        fixed: group -> policy states that stay in the pool for the whole run (other runs'
            snapshots, ``train.pool_from``), drawn alongside the own snapshots; with them
            ``size`` may be 0 (only fixed members).
    """

    def __init__(
        self,
        policies: dict[str, SwitchablePolicy],
        size: int,
        probability: float,
        rng: random.Random,
        fixed: dict[str, list[dict[str, Any]]] | None = None,
    ) -> None:
        fixed = {g: list(states) for g, states in (fixed or {}).items() if states}
        unknown = sorted(set(fixed) - set(policies))
        if unknown:
            raise ValueError(f"fixed pool members for unknown group(s) {unknown}")
        if size < (0 if fixed else 1):
            raise ValueError(f"train.opponent_pool={size} must be >= 1 to enable the pool")
        if not 0.0 <= probability <= 1.0:
            raise ValueError(f"train.pool_probability={probability} must be in [0, 1]")
        self.policies = policies
        self.snapshots: dict[str, deque] = {g: deque(maxlen=size) for g in policies}
        self.fixed = fixed
        self.probability = probability
        self.rng = rng
        self.opponent: str | None = None

    def snapshot(self) -> None:
        """Store the current weights of every group."""
        for g, pol in self.policies.items():
            state = {k: v.detach().clone() for k, v in pol.live.state_dict().items()}
            self.snapshots[g].append(state)

    def next_batch(self) -> str | None:
        """Choose the next batch's set-up; returns the group played by a snapshot (or None)."""
        for pol in self.policies.values():
            pol.use_snapshot = False
        self.opponent = None
        members = {g: [*self.snapshots[g], *self.fixed.get(g, [])] for g in self.policies}
        ready = [g for g, states in members.items() if states]
        if ready and self.rng.random() < self.probability:
            g = self.rng.choice(ready)
            pol = self.policies[g]
            pol.frozen.load_state_dict(self.rng.choice(members[g]))
            pol.use_snapshot = True
            self.opponent = g
        return self.opponent

    def state_dict(self) -> dict[str, Any]:
        """The own snapshots, for checkpoints (the fixed members are read again from their
        files when a run resumes)."""
        return {g: list(s) for g, s in self.snapshots.items()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore snapshots from :meth:`state_dict`."""
        for g, snaps in state.items():
            keys = list(self.policies[g].frozen.state_dict())
            self.snapshots[g].extend(named_keys(s, keys) for s in snaps)
