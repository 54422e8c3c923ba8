"""Several self-play lineages trained together (``train.population=N``).

One self-play lineage learns its own partner: predator-prey prey trained against one
predator team keep prey alive against that team and not against predators they never met,
while prey trained against a *mix* of four independently trained predator lineages
transferred best of everything tried (docs/learning.md, "A mix of learned predator lineages
transfers better than one"). This is the self-play form of that mix, still pure self-play
(no fixed or scripted team): every group has ``N`` lineages, each with its own networks,
optimizer, target network and replay buffer, built from the run's seed one after the other.
For every collector batch one lineage per group is drawn uniformly and independently, so
every prey lineage meets every predator lineage; the drawn lineages play the batch and only
they learn from it, with the schedule of a one-lineage run (the update cost per world step
does not change, each lineage gets ``1/N`` of the data: give the run ``N`` times the
episodes for as many updates per lineage).

Lineage 0 is the run's result: ``final.pt``, ``best.pt``, the snapshots and the in-training
evaluations hold and play it; the others are written at the end as
``checkpoints/lineage<k>.pt`` (play one with ``scripts/faceoff.py RUN OPP --which lineage1``),
and ``last.pt`` holds all of them for an exact resume. Each episode's record in
``episodes.jsonl`` has ``<group>/lineage``: the lineage that played the batch in which the
episode ended (episodes straddle batches).

Why not torchrl's ``MultiAgentMLP(n_agents=...)`` stacks or ``tensordict``'s ``vmap`` over
stacked parameters: only one lineage per group plays a batch, so there is nothing to batch
over; plain separate agents keep every algorithm's loss and optimizer as they are.

Lineages switch at batch boundaries, mid-episode: the LSTM state an episode carries into a
batch came from the lineage that played the previous one (as with the opponent pool's
switches, an inconsistency we accept). With ``N = 1`` (the default) nothing here runs and a
run is bit-identical to one without the option.
"""

from __future__ import annotations

import random
from collections.abc import Callable
from typing import Any

from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn

from gamfq_trl.algorithms import GroupAgent

__all__ = ["LineageSwitch", "Population", "check_population", "lineage_name", "reject_clashes"]


def lineage_name(k: int) -> str:
    """Checkpoint name (without ``.pt``) of lineage ``k >= 1`` at the end of a run."""
    return f"lineage{k}"


def check_population(
    size: int, shared_network: bool, pool: bool, fixed: bool, init_from: bool
) -> None:
    """One-line errors for a ``train.population`` that cannot work with the other options."""
    if size < 1:
        raise ValueError(f"train.population={size} must be >= 1 (1: one lineage, plain self-play)")
    if size == 1:
        return
    reject_clashes(f"train.population={size}", shared_network, pool, fixed, init_from)


def reject_clashes(
    option: str, shared_network: bool, pool: bool, fixed: bool, init_from: bool = False
) -> None:
    """The one-line error for ``option`` (e.g. ``"train.population=3"``) set together with
    an option it does not combine with: the first of those that is on."""
    clashes = {
        "a network shared by both groups (train.shared_network, on by default for battle "
        "tasks; set train.shared_network=false)": shared_network,
        "an opponent pool (train.opponent_pool / train.pool_from)": pool,
        "fixed opponents (train.fixed_opponents)": fixed,
        "a warm start (train.init_from)": init_from,
    }
    for what, on in clashes.items():
        if on:
            raise ValueError(f"{option} does not combine with {what}")


class LineageSwitch(TensorDictModuleBase):
    """Acts with the policy of lineage :attr:`index` (the collector holds this module, so a
    switch needs no collector rebuild). Every member reads and writes the same keys."""

    def __init__(self, members: list[TensorDictModuleBase]) -> None:
        super().__init__()
        self.members = nn.ModuleList(members)
        self.in_keys = list(members[0].in_keys)
        self.out_keys = list(members[0].out_keys)
        self.index = 0

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Act with the current lineage's policy."""
        return self.members[self.index](tensordict)


class Population:
    """``N`` lineages of agents and replay buffers, and which lineage plays each group.

    Args:
        lineages: ``N`` agent dicts (group -> agent), lineage 0 first.
        make_buffers: agents -> their replay buffers (group -> buffer).
        rng: a seeded ``random.Random`` for the draws.
    """

    def __init__(
        self,
        lineages: list[dict[str, GroupAgent]],
        make_buffers: Callable[[dict[str, GroupAgent]], dict[str, Any]],
        rng: random.Random,
    ) -> None:
        self.lineages = lineages
        self.buffers = [make_buffers(agents) for agents in lineages]
        self.groups = list(lineages[0])
        self.switches = {
            g: LineageSwitch([agents[g].policy for agents in lineages]) for g in self.groups
        }
        self.rng = rng
        self.current = dict.fromkeys(self.groups, 0)

    @property
    def size(self) -> int:
        """The number of lineages per group."""
        return len(self.lineages)

    def draw(self) -> dict[str, int]:
        """Draw the lineage of every group for the next batch (uniform, independent)."""
        if self.size > 1:
            self.current = {g: self.rng.randrange(self.size) for g in self.groups}
        for g, switch in self.switches.items():
            switch.index = self.current[g]
        return dict(self.current)

    def agents(self) -> dict[str, GroupAgent]:
        """Group -> the agent of its current lineage (who plays and learns this batch)."""
        return {g: self.lineages[k][g] for g, k in self.current.items()}

    def current_buffers(self) -> dict[str, Any]:
        """Group -> the replay buffer of its current lineage."""
        return {g: self.buffers[k][g] for g, k in self.current.items() if g in self.buffers[k]}

    def all_agents(self) -> list[GroupAgent]:
        """Every lineage's agents (for the exploration and learning-rate schedules)."""
        return [a for agents in self.lineages for a in agents.values()]

    def named_buffers(self) -> dict[str, Any]:
        """Every buffer under a unique name (``group`` for lineage 0, ``group@k`` for the
        others): what the run state saves and restores."""
        out = {}
        for k, buffers in enumerate(self.buffers):
            for g, b in buffers.items():
                out[g if k == 0 else f"{g}@{k}"] = b
        return out

    def state_dict(self) -> dict[str, Any]:
        """The draw state (which lineage plays, the RNG), for ``last.pt``."""
        return {"current": dict(self.current), "rng": self.rng.getstate()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict` (and point the switches at the saved lineages)."""
        self.rng.setstate(state["rng"])
        self.current = dict(state["current"])
        for g, switch in self.switches.items():
            switch.index = self.current[g]
