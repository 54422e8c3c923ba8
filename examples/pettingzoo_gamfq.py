"""GAMFQ on a stock MAgent2 environment through torchrl's ``PettingZooWrapper``.

This example uses only public names of ``gamfq_trl`` (no ``gamfq_trl.envs``): MAgent2's own
``adversarial_pursuit_v4`` (groups ``predator`` and ``prey``), the transforms of
:mod:`gamfq_trl.transforms`, the modules of :mod:`gamfq_trl.modules`, the loss
:class:`~gamfq_trl.objectives.MeanFieldDQNLoss`, and torchrl's ``Collector``, replay buffer
and ``SoftUpdate``:

* ``PettingZooWrapper(..., use_mask=True, done_on_any=False)`` gives, per group ``g``,
  ``(g, "observation")`` (the MAgent2 view grid, ``[n, H, W, C]``; with ``minimap_mode=True``
  its last two channels hold the agent's position), ``(g, "mask")`` (alive), ``(g, "action")``,
  ``(g, "reward")`` and ``(g, "terminated")``; agents stay in the tensors after they die.
* :func:`~gamfq_trl.transforms.mean_field_transforms` adds what the modules also read:
  ``(g, "position")``, ``(g, "neighbor_index")`` / ``(g, "neighbor_mask")`` (the ``K`` nearest
  teammates within Manhattan radius ``R``), ``(g, "prev_action")`` and ``(g, "view")`` (the grid
  in CHW); the layout is the one of ``docs/data_layout.md``.
* the LSTM's zero state at every reset comes from its ``make_tensordict_primer()``, which the
  collector registers itself (``auto_register_policy_transforms=True``).

Each group has its own network, trained by self-play with :class:`MeanFieldDQNLoss` on
replayed transitions, and a soft-updated target network.

It learns in its half minute: the greedy predators tag prey more often after training than
before (prey tagged per predator per step on fixed-seed maps, e.g. 0.003 -> 0.036 for seed
0; ``tests/test_example.py`` asserts it for two seeds). What made that possible, measured:
``tag_penalty=0`` (the stock -0.2 per attack makes attacking a loss while ~1-2 % of random
attacks hit), the flattened-grid view encoder (``"mlp"``: the two stride-2 convolutions
blur which of the 8 attack cells holds the prey), a 25x25 map (7 predators, 15 prey: more
samples per env step, where the step is the cost), epsilon-greedy exploration (1 -> 0.05
over the first half), the double-DQN target and 8 updates of 64 transitions per 50 frames.

Run: ``python examples/pettingzoo_gamfq.py`` (one CPU thread, about 35 s on a loaded 2-core
machine).
"""

from __future__ import annotations

import time

import torch
from magent2.environments import adversarial_pursuit_v4
from tensordict.nn import TensorDictSequential
from tensordict.nn.probabilistic import InteractionType, set_interaction_type
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import PettingZooWrapper, TransformedEnv
from torchrl.modules.utils import get_primers_from_module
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
from gamfq_trl.transforms import mean_field_transforms, n_actions_of


def make_env(
    map_size: int = 25,
    max_cycles: int = 25,
    seed: int = 0,
    radius: int = 6,
    max_neighbors: int = 4,
) -> TransformedEnv:
    """MAgent2's adversarial pursuit, one tensor per group (agents kept after they die), with
    the mean-field inputs added by :func:`~gamfq_trl.transforms.mean_field_transforms`.

    ``tag_penalty=0``: the predators' only reward is then +1 per tag of a prey. With the
    stock -0.2 per attack action, and ~1-2 % of exploring attacks hitting a prey, attacking
    costs more than it earns and the predators learn to (almost) stop attacking: for seed 0,
    0.005 prey tagged per predator per step after training, against 0.036 with 0."""
    pz = adversarial_pursuit_v4.parallel_env(
        map_size=map_size, max_cycles=max_cycles, minimap_mode=True, tag_penalty=0.0
    )
    base = PettingZooWrapper(pz, use_mask=True, done_on_any=False)
    base.set_seed(seed)
    transforms = mean_field_transforms(
        base, radius=radius, max_neighbors=max_neighbors, map_size=map_size
    )
    return TransformedEnv(base, transforms)


def gamfq_network(
    group: str, n_agents: int, view_shape: tuple[int, int, int], n_actions: int, hidden: int
) -> TensorDictSequential:
    """Encoder (previous action + the flattened view grid) -> LSTM -> message -> GAT ->
    hard attention -> gated mean action of the kept teammates -> Q head. Named modules: the
    loss's parameter keys then read ``q_network_params.module.gat.module.att_self``."""
    return TensorDictSequential(
        {
            "encoder": ObservationEncoder(
                n_actions,
                hidden,
                group=group,
                view_shape=view_shape,
                view_encoder="mlp",  # every cell its own weights: aiming a tag needs them
                in_keys=[(group, "prev_action"), (group, "view")],
            ),
            "lstm": MultiAgentLSTM(hidden, hidden, group=group, n_agents=n_agents),
            "message": MessageEncoder(hidden, hidden, group=group),
            "gat": GATScheduler(hidden, hidden, heads=2, group=group),
            "hard_attention": HardAttention(hidden, hidden, group=group),
            "mean_action": MeanActionAggregator(group=group, gate_key=(group, "gate")),
            "q_head": QHead(hidden, n_actions, hidden, group=group),
        }
    )


def greedy_rewards(
    env: TransformedEnv, policy: TensorDictSequential, steps: int, seed: int, episodes: int
) -> dict[str, float]:
    """Mean reward per agent-step of each group over ``episodes`` greedy rollouts of
    ``steps``, on the maps of ``seed`` (reseeded, so the same maps before and after
    training). With ``tag_penalty=0`` the predators' value is prey tagged per predator per
    step, the prey's minus the times tagged per prey per step."""
    env.set_seed(seed)
    out = dict.fromkeys(env.group_map, 0.0)
    with torch.no_grad(), set_interaction_type(InteractionType.DETERMINISTIC):
        for _ in range(episodes):
            td = env.rollout(steps, policy, break_when_any_done=False)
            for g in env.group_map:
                out[g] += float(td["next", g, "reward"].mean()) / episodes
    return out


def main(
    batches: int = 40,
    frames_per_batch: int = 50,
    updates_per_batch: int = 8,
    batch_size: int = 64,
    hidden: int = 32,
    map_size: int = 25,
    max_cycles: int = 25,
    lr: float = 1e-3,
    eval_episodes: int = 8,
    seed: int = 0,
    threads: int = 1,
) -> dict[str, object]:
    """Collect ``batches`` batches of ``frames_per_batch`` env steps; after each, train both
    groups for ``updates_per_batch`` gradient steps on ``batch_size`` replayed transitions.

    Returns ``{"losses": {group: [loss per update]}, "param_change": {group: L2 distance of
    the trained parameters from the initial ones}, "greedy_before" / "greedy_after": {group:
    mean reward per agent-step of the greedy policy (see :func:`greedy_rewards`)},
    "seconds": wall time}``.
    """
    start = time.perf_counter()
    torch.set_num_threads(threads)  # small networks: one thread is fastest
    torch.manual_seed(seed)
    env = make_env(map_size=map_size, max_cycles=max_cycles, seed=seed)
    n_actions = n_actions_of(env)

    nets, losses, optims, updaters, policies, selectors = {}, {}, {}, {}, [], []
    for g, agents in env.group_map.items():  # predator, prey
        view_shape = tuple(env.observation_spec[g, "view"].shape[-3:])
        net = gamfq_network(g, len(agents), view_shape, n_actions[g], hidden)
        # epsilon-greedy (temperature 0), epsilon 1 -> 0.05 over the first half of training
        selector = BoltzmannActionSelector(
            group=g,
            temperature_start=0.0,
            temperature_end=0.0,
            epsilon_start=1.0,
            epsilon_end=0.05,
        )
        policies.append(TensorDictSequential(net, selector))
        selectors.append(selector)
        nets[g] = net
        # double DQN target; Huber loss (the default) on rewards that are already +-1
        losses[g] = MeanFieldDQNLoss(net, group=g, gamma=0.95, target="double")
        optims[g] = torch.optim.Adam(losses[g].parameters(), lr=lr)
        updaters[g] = SoftUpdate(losses[g], tau=0.05)
    policy = TensorDictSequential(*policies)

    def flat(g: str) -> torch.Tensor:
        return torch.nn.utils.parameters_to_vector(nets[g].parameters()).detach().clone()

    initial = {g: flat(g) for g in nets}
    keys = sorted({k for loss in losses.values() for k in loss.in_keys}, key=str)
    buffer = TensorDictReplayBuffer(storage=LazyTensorStorage(5_000), batch_size=batch_size)
    # the evaluation env is a second copy: the collector owns (and resets) ``env``
    eval_env = make_env(map_size=map_size, max_cycles=max_cycles, seed=seed + 1)
    eval_env.append_transform(get_primers_from_module(policy))  # what the collector does
    collector = Collector(
        env,
        policy,
        frames_per_batch=frames_per_batch,
        total_frames=frames_per_batch * batches,
        auto_register_policy_transforms=True,  # adds the LSTM primers to env
    )
    before = greedy_rewards(eval_env, policy, max_cycles, seed + 1, eval_episodes)

    history: dict[str, list[float]] = {g: [] for g in env.group_map}
    for i, batch in enumerate(collector):  # batch: [frames_per_batch] env steps
        buffer.extend(batch.reshape(-1).select(*keys, strict=False))
        for _ in range(updates_per_batch):
            sample = buffer.sample()
            for g, loss_module in losses.items():
                out = loss_module(sample)
                loss = sum(out[k] for k in loss_module.out_keys if k.startswith("loss"))
                optims[g].zero_grad()
                loss.backward()
                torch.nn.utils.clip_grad_norm_(loss_module.parameters(), 10.0)
                optims[g].step()
                updaters[g].step()
                history[g].append(float(loss.detach()))
        for sel in selectors:  # anneal exploration over the first half
            sel.set_progress((i + 1) / (0.5 * batches))
    collector.shutdown()
    after = greedy_rewards(eval_env, policy, max_cycles, seed + 1, eval_episodes)
    env.close()
    eval_env.close()

    change = {g: float((flat(g) - initial[g]).norm()) for g in nets}
    seconds = time.perf_counter() - start
    for g in history:
        print(
            f"{g}: loss {history[g][0]:.4f} -> {history[g][-1]:.4f}, |dtheta| {change[g]:.3f}, "
            f"greedy reward/step {before[g]:+.4f} -> {after[g]:+.4f}"
        )
    print(
        f"greedy evaluation ({eval_episodes} episodes on the maps of seed {seed + 1}): prey "
        f"tagged per predator per step {before['predator']:.4f} before training, "
        f"{after['predator']:.4f} after"
    )
    print(f"{seconds:.1f} s")
    return {
        "losses": history,
        "param_change": change,
        "greedy_before": before,
        "greedy_after": after,
        "seconds": seconds,
    }


if __name__ == "__main__":
    main()
