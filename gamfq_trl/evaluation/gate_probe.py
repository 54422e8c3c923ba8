"""A synthetic control task for GAMFQ's hard attention (issue 11, README "GAMFQ's gate").

Every world has ``n`` agents, half of them *informative* (the first observation feature is 1)
and half *noise* (0); every agent has ``K`` neighbour slots, half holding informative
neighbours and half noise ones, in random order. All previous actions are uniform random.
An agent's reward for its (random) action ``a`` is the share of its informative neighbours
whose previous action was ``a``, so ``Q(s, a, a~) = a~[a]`` fits the reward exactly when the
gate keeps exactly the informative neighbours, and only partly when it keeps everyone. The
noise control replaces the previous actions the network sees by fresh random ones: then no
neighbour tells anything, and a sound gate drops them.

The value network is GAMFQ's own (:func:`gamfq_trl.algorithms.gamfq.gate_modules`: message ->
GAT -> hard attention -> gated mean action, then a :class:`~gamfq_trl.modules.QHead`) on an
observation encoder (no LSTM, one-step bandit: ``gamma = 0``), trained by
:class:`~gamfq_trl.objectives.MeanFieldDQNLoss` with the gate's loss terms.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictSequential

from gamfq_trl.algorithms.gamfq import GAMFQConfig, gate_loss_options, gate_modules
from gamfq_trl.modules import ObservationEncoder, QHead
from gamfq_trl.objectives import MeanFieldDQNLoss

GROUP = "agents"


@dataclass
class GateProbeResult:
    """Mean keep probability ``sigmoid(gate_logit)`` on a held-out batch.

    Attributes:
        informative: over the informative neighbour slots, after training.
        noise: over the noise neighbour slots, after training.
        before: over all slots, before training.
        after: over all slots, after training.
        seconds: training wall time.
    """

    informative: float
    noise: float
    before: float
    after: float
    seconds: float


def gate_task_batch(
    generator: torch.Generator,
    *,
    worlds: int = 32,
    agents: int = 12,
    slots: int = 6,
    actions: int = 3,
    obs_dim: int = 4,
    noise_control: bool = False,
) -> tuple[TensorDict, torch.Tensor]:
    """One batch of bandit transitions and the ``[worlds, agents, slots]`` bool mask of the
    informative neighbour slots (see the module docstring)."""
    g, b, n, k = GROUP, worlds, agents, slots
    kind = torch.zeros(b, n)
    kind[:, : n // 2] = 1.0
    obs = torch.cat([kind.unsqueeze(-1), torch.randn(b, n, obs_dim - 1, generator=generator)], -1)
    index = torch.cat(
        [
            torch.randint(0, n // 2, (b, n, k // 2), generator=generator),
            torch.randint(n // 2, n, (b, n, k - k // 2), generator=generator),
        ],
        dim=-1,
    )
    index = index.gather(-1, torch.rand(b, n, k, generator=generator).argsort(-1))
    informative = index < n // 2
    eye = torch.eye(actions)
    prev = eye[torch.randint(actions, (b, n), generator=generator)]
    seen = eye[torch.randint(actions, (b, n), generator=generator)] if noise_control else prev
    neigh = prev[torch.arange(b).view(b, 1, 1), index]  # [b, n, k, A]
    share = (neigh * informative.unsqueeze(-1)).sum(-2) / informative.sum(-1, keepdim=True)
    action = torch.randint(actions, (b, n), generator=generator)
    step = {
        "observation": obs,
        "prev_action": seen,
        "neighbor_index": index,
        "neighbor_mask": torch.ones(b, n, k, dtype=torch.bool),
        "mask": torch.ones(b, n, dtype=torch.bool),
    }
    nxt = {
        **step,
        "reward": share.gather(-1, action.unsqueeze(-1)),
        "terminated": torch.ones(b, n, 1, dtype=torch.bool),
    }
    td = TensorDict({g: {**step, "action": action}, "next": {g: nxt}}, [b])
    return td, informative


def train_gate_probe(
    gate: str,
    *,
    noise_control: bool = False,
    updates: int = 300,
    lr: float = 1e-3,
    hidden: int = 32,
    seed: int = 0,
    **options: float,
) -> GateProbeResult:
    """Train GAMFQ's value network with ``algo.gate=gate`` on fresh batches of the task and
    return its keep probabilities (``options``: further :class:`GAMFQConfig` fields)."""
    torch.manual_seed(seed)
    generator = torch.Generator().manual_seed(seed + 1)
    # the probe has no LSTM: its encoder writes the agent state where the LSTM would
    # (``hidden``), so the gate modules are built as for the recurrent trunk
    cfg = GAMFQConfig(hidden=hidden, gat_hidden=hidden, gate=gate, recurrent=True, **options)
    td, _ = gate_task_batch(generator)
    obs_dim, actions = td[GROUP, "observation"].shape[-1], td[GROUP, "prev_action"].shape[-1]
    network = TensorDictSequential(
        {
            "encoder": ObservationEncoder(
                obs_dim, hidden, group=GROUP, out_keys=[(GROUP, "hidden")]
            ),
            **gate_modules(GROUP, cfg),
            "q_head": QHead(hidden, actions, hidden, group=GROUP),
        }
    )
    loss = MeanFieldDQNLoss(
        network,
        gamma=0.0,
        target="max",
        delay_value=False,
        group=GROUP,
        **gate_loss_options(cfg),
    )
    optimizer = torch.optim.Adam(loss.parameters(), lr=lr)
    held_out = gate_task_batch(torch.Generator().manual_seed(10_000 + seed))

    def keep() -> tuple[float, float, float]:
        batch, informative = held_out
        with torch.no_grad():
            out = loss._run_network(batch.clone(), loss.q_network_params)
        p = torch.sigmoid(out[GROUP, "gate_logit"])
        return p[informative].mean().item(), p[~informative].mean().item(), p.mean().item()

    before = keep()[2]
    start = time.perf_counter()
    for _ in range(updates):
        batch, _ = gate_task_batch(generator, noise_control=noise_control)
        terms = loss(batch)
        total = sum(v for key, v in terms.items() if key.startswith("loss"))
        optimizer.zero_grad()
        total.backward()
        optimizer.step()
    seconds = time.perf_counter() - start
    informative, noise, after = keep()
    return GateProbeResult(informative, noise, before, after, seconds)
