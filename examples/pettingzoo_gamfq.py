"""GAMFQ on a stock MAgent2 environment through torchrl's ``PettingZooWrapper``.

This example does not use ``gamfq_trl.envs``: it composes the GAMFQ modules by hand on
MAgent2's own ``adversarial_pursuit_v4`` (groups ``predator`` and ``prey``), to show what the
modules need from an environment and how to provide it with torchrl transforms:

* ``PettingZooWrapper(..., use_mask=True, done_on_any=False)`` gives, per group ``g``,
  ``(g, "observation")`` (the MAgent2 view grid, ``[n, H, W, C]``), ``(g, "mask")`` (alive),
  ``(g, "action")``, ``(g, "reward")`` and ``(g, "terminated")``; agents stay in the tensors
  after they die.
* the modules also read ``(g, "view")`` (the grid in CHW), ``(g, "neighbor_index")`` /
  ``(g, "neighbor_mask")`` (who an agent averages over and exchanges messages with),
  ``(g, "prev_action")`` (one-hot of the last action) and the LSTM state. The transforms
  below add them; the layout is the one of ``docs/data_layout.md``.

Each group has its own network, trained by self-play with :class:`MeanFieldDQNLoss` on
replayed transitions, and a soft-updated target network.

Run: ``python examples/pettingzoo_gamfq.py`` (CPU, about a minute).
"""

from __future__ import annotations

import torch
from magent2.environments import adversarial_pursuit_v4
from tensordict import TensorDictBase
from tensordict.nn import TensorDictSequential
from torchrl.collectors import Collector
from torchrl.data import Binary, Composite, LazyTensorStorage, TensorDictReplayBuffer, Unbounded
from torchrl.envs import Compose, PermuteTransform, PettingZooWrapper, Transform, TransformedEnv
from torchrl.objectives import SoftUpdate

from gamfq_trl.modules import (
    BoltzmannActionSelector,
    GATScheduler,
    HardAttention,
    MeanActionAggregator,
    MessageEncoder,
    MultiAgentLSTM,
    ObservationEncoder,
    QHead,
)
from gamfq_trl.objectives import MeanFieldDQNLoss

# --------------------------------------------------------------------------------------------
# Transforms: what the wrapper does not provide
# --------------------------------------------------------------------------------------------


class TeammateNeighbourhood(Transform):
    """Add ``(g, "neighbor_index")`` and ``(g, "neighbor_mask")`` for every group.

    The neighbourhood of agent ``j`` is every *other* agent of its group (``K = n - 1``
    slots, in agent order); a slot is real when both ``j`` and that teammate are alive
    (``(g, "mask")``). The stock observation is an egocentric grid without the agents'
    positions, so a radius-``R`` or K-nearest neighbourhood is not recoverable here; with
    positions, sort the teammates by distance and mask those beyond ``R`` instead.

    Args:
        group_sizes: ``{group: number of agents}`` (``env.group_map`` sizes).
    """

    def __init__(self, group_sizes: dict[str, int]) -> None:
        super().__init__()
        self.group_sizes = dict(group_sizes)
        for g, n in self.group_sizes.items():
            if n < 2:
                raise ValueError(f"group {g!r} has {n} agent(s): no teammates to average over")
            # row j: 0..n-1 without j
            others = torch.arange(n).expand(n, n)[~torch.eye(n, dtype=torch.bool)]
            self.register_buffer(f"_index_{g}", others.reshape(n, n - 1))

    def _index(self, g: str) -> torch.Tensor:
        return getattr(self, f"_index_{g}")

    def _add(self, td: TensorDictBase) -> TensorDictBase:
        for g in self.group_sizes:
            alive = td.get((g, "mask"))  # [*B, n]
            index = self._index(g).to(alive.device).expand(*alive.shape, -1)  # [*B, n, n-1]
            neighbour_alive = torch.gather(
                alive.unsqueeze(-2).expand(*alive.shape, alive.shape[-1]), -1, index
            )
            td.set((g, "neighbor_index"), index.clone())
            td.set((g, "neighbor_mask"), neighbour_alive & alive.unsqueeze(-1))
        return td

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return self._add(next_tensordict)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase):
        return self._add(tensordict_reset)

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        for g, n in self.group_sizes.items():
            sub = observation_spec[g]
            lead = sub.shape[:-1]  # env batch dims (none for PettingZoo)
            shape = (*lead, n, n - 1)
            sub["neighbor_index"] = Unbounded(shape, dtype=torch.int64, device=sub.device)
            sub["neighbor_mask"] = Binary(n=n - 1, shape=shape, dtype=torch.bool, device=sub.device)
        return observation_spec


class PreviousActionOneHot(Transform):
    """Add ``(g, "prev_action")``: the one-hot of the action each agent took at the previous
    step (zeros at reset and for agents that were dead), for every group.

    Args:
        n_actions: ``{group: number of discrete actions}``.
    """

    def __init__(self, n_actions: dict[str, int]) -> None:
        super().__init__()
        self.n_actions = dict(n_actions)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase):
        for g, a in self.n_actions.items():
            alive = tensordict_reset.get((g, "mask"))
            tensordict_reset.set((g, "prev_action"), torch.zeros(*alive.shape, a))
        return tensordict_reset

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase):
        for g, a in self.n_actions.items():
            action = tensordict.get((g, "action"))
            acted = tensordict.get((g, "mask")).unsqueeze(-1)
            one_hot = torch.nn.functional.one_hot(action, a).float() * acted
            next_tensordict.set((g, "prev_action"), one_hot)
        return next_tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        for g, a in self.n_actions.items():
            sub = observation_spec[g]
            sub["prev_action"] = Unbounded((*sub.shape, a), device=sub.device)
        return observation_spec


# --------------------------------------------------------------------------------------------
# Environment
# --------------------------------------------------------------------------------------------


def make_env(map_size: int = 15, max_cycles: int = 25, seed: int = 0) -> PettingZooWrapper:
    """MAgent2's adversarial pursuit, one tensor per group (agents kept after they die)."""
    pz = adversarial_pursuit_v4.parallel_env(
        map_size=map_size, max_cycles=max_cycles, minimap_mode=False
    )
    env = PettingZooWrapper(pz, use_mask=True, done_on_any=False)
    env.set_seed(seed)
    return env


def n_actions_of(env: PettingZooWrapper) -> dict[str, int]:
    """Discrete actions per group, from the wrapper's action spec."""
    return {g: int(env.full_action_spec[g, "action"].space.n) for g in env.group_map}


def mean_field_transforms(env: PettingZooWrapper) -> list[Transform]:
    """The view grid in CHW as ``(g, "view")`` (the raw ``(g, "observation")`` stays), the
    teammate neighbourhood and the one-hot previous action, for every group of ``env``."""
    groups = {g: len(agents) for g, agents in env.group_map.items()}
    views = [
        PermuteTransform((-1, -3, -2), in_keys=[(g, "observation")], out_keys=[(g, "view")])
        for g in groups
    ]
    return [*views, TeammateNeighbourhood(groups), PreviousActionOneHot(n_actions_of(env))]


# --------------------------------------------------------------------------------------------
# Agents: the GAMFQ network of one group
# --------------------------------------------------------------------------------------------


def gamfq_network(group: str, view_shape: tuple[int, int, int], n_actions: int, hidden: int):
    """Encoder (previous action + conv over the view grid) -> LSTM -> message -> GAT ->
    hard attention -> gated mean action of the kept teammates -> Q head."""
    lstm = MultiAgentLSTM(hidden, hidden, group=group)
    net = TensorDictSequential(
        ObservationEncoder(
            n_actions,
            hidden,
            group=group,
            view_shape=view_shape,
            in_keys=[(group, "prev_action"), (group, "view")],
        ),
        lstm,
        MessageEncoder(hidden, hidden, group=group),
        GATScheduler(hidden, hidden, heads=2, group=group),
        HardAttention(hidden, hidden, group=group),
        MeanActionAggregator(group=group, gate_key=(group, "gate")),
        QHead(hidden, n_actions, hidden, group=group),
    )
    return net, lstm


def main(
    updates: int = 20,
    frames_per_batch: int = 50,
    batch_size: int = 16,
    hidden: int = 32,
    map_size: int = 15,
    seed: int = 0,
) -> dict[str, object]:
    """Train both groups for ``updates`` gradient steps each (one per collected batch).

    Returns ``{"losses": {group: [loss per update]}, "param_change": {group: L2 distance of
    the trained parameters from the initial ones}}``.
    """
    torch.manual_seed(seed)
    base = make_env(map_size=map_size, seed=seed)
    groups = {g: len(agents) for g, agents in base.group_map.items()}  # predator, prey
    n_actions = n_actions_of(base)
    transforms = mean_field_transforms(base)

    nets, losses, optims, updaters, policies, primers = {}, {}, {}, {}, [], []
    for g, n in groups.items():
        h, w, c = base.observation_spec[g, "observation"].shape[-3:]
        net, lstm = gamfq_network(g, (c, h, w), n_actions[g], hidden)
        primers.append(lstm.make_primer(n))  # zero LSTM state at every reset
        selector = BoltzmannActionSelector(
            group=g, temperature_start=1.0, temperature_end=0.1, epsilon_start=0.5
        )
        policies.append(TensorDictSequential(net, selector))
        nets[g] = net
        losses[g] = MeanFieldDQNLoss(net, group=g, gamma=0.95, temperature=1.0)
        optims[g] = torch.optim.Adam(losses[g].parameters(), lr=1e-3)
        updaters[g] = SoftUpdate(losses[g], tau=0.05)
    env = TransformedEnv(base, Compose(*transforms, *primers))
    policy = TensorDictSequential(*policies)

    def flat(g: str) -> torch.Tensor:
        return torch.nn.utils.parameters_to_vector(nets[g].parameters()).detach().clone()

    initial = {g: flat(g) for g in nets}
    keys = sorted({k for loss in losses.values() for k in loss.in_keys}, key=str)
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(5_000), batch_size=batch_size)
    collector = Collector(
        env,
        policy,
        frames_per_batch=frames_per_batch,
        total_frames=frames_per_batch * updates,
        auto_register_policy_transforms=False,
    )

    history: dict[str, list[float]] = {g: [] for g in groups}
    for i, batch in enumerate(collector):  # batch: [frames_per_batch] env steps
        buffer.extend(batch.reshape(-1).select(*keys, strict=False))
        sample = buffer.sample()
        for g in groups:
            loss = losses[g](sample)["loss"]
            optims[g].zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(losses[g].parameters(), 10.0)
            optims[g].step()
            updaters[g].step()
            history[g].append(float(loss.detach()))
        for sel in (p[-1] for p in policies):  # anneal exploration
            sel.set_progress((i + 1) / updates)
    collector.shutdown()
    env.close()

    change = {g: float((flat(g) - initial[g]).norm()) for g in nets}
    for g in groups:
        print(f"{g}: loss {history[g][0]:.4f} -> {history[g][-1]:.4f}, |dtheta| {change[g]:.3f}")
    return {"losses": history, "param_change": change}


if __name__ == "__main__":
    main()
