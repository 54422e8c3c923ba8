"""How often the slots' tie-break changes what an agent observes (``env.slot_order``).

Fixed teams play each other (``python tie_share.py battle chaser``, 4 worlds x 120 steps);
at every step each agent's K observation slots are built in ``column`` and in ``ego`` order
from the same state, and the script counts agent-steps on which the slot vector differs,
on which the *set* of entities in the slots differs, and on which all K slots are full.
"""

from __future__ import annotations

import sys

import numpy as np
import torch
from tensordict.nn import TensorDictSequential
from torchrl.envs.utils import step_mdp

from gamfq_trl.envs import make_env
from gamfq_trl.envs.features import SLOT_WIDTH, reference_features, slot_ranks
from gamfq_trl.evaluation.opponents import make_opponent

torch.set_num_threads(1)
task, opponent = sys.argv[1], sys.argv[2] if len(sys.argv) > 2 else "scripted"
B, T = 4, 120
env = make_env(task, num_envs=B, seed=1, max_steps=T)
groups = env.group_names
policy = TensorDictSequential(
    *[
        make_opponent(opponent, task, g, map_size=env.task.map_size, n_actions=env.n_actions[g])
        for g in groups
    ]
)
sizes = [env.n_agents[g] for g in groups]
N, K, A = sum(sizes), env._K, env._A
starts = np.cumsum([0, *sizes[:-1]])
nb_lo, nb_hi = np.repeat(starts, sizes), np.repeat(starts + np.array(sizes), sizes)
row_r = np.repeat(np.array([env.radius[g] for g in groups], np.float32), sizes)
ranks = {o: slot_ranks(sizes, env._n_food, o) for o in ("column", "ego")}
counts = {g: dict(steps=0, ordered=0, set=0, full=0) for g in groups}


def as_set(slots: np.ndarray) -> np.ndarray:
    """Slots sorted by (dx, dy, present): equal arrays iff the same entities."""
    key = slots[..., 5] * 1000 + slots[..., 6] * 10 + slots[..., 0] * 0.1
    return np.take_along_axis(slots, np.argsort(key, -1)[..., None], -2)


td = env.reset()
for _ in range(T):
    td = env.step(policy(td))
    s = env.state_arrays()
    obs = {
        o: reference_features(
            s["position"], s["alive"], s["hp"], env._prev, env._last_rew, env._team,
            len(groups), N, row_r, nb_lo, nb_hi, K, A,
            np.float32(1 / (env.task.map_size - 1)), np.float32(1 / env.task.reward_scale), r,
        )["observation"]
        for o, r in ranks.items()
    }  # fmt: skip
    for i, g in enumerate(groups):
        rows = slice(starts[i], starts[i] + sizes[i])
        alive = s["alive"][:, rows]
        a, b = (obs[o][:, rows, 4 + A :].reshape(B, sizes[i], K, SLOT_WIDTH) for o in ranks)
        c = counts[g]
        c["steps"] += int(alive.sum())
        c["ordered"] += int((~np.all(np.isclose(a, b), axis=(-1, -2)) & alive).sum())
        c["set"] += int((~np.all(np.isclose(as_set(a), as_set(b)), axis=(-1, -2)) & alive).sum())
        c["full"] += int(((a[..., 0].sum(-1) == K) & alive).sum())
    td = step_mdp(td)
for g, c in counts.items():
    n = c["steps"]
    print(
        f"{g}: {n} agent-steps; slot vector differs {c['ordered'] / n:.1%}, slot set differs "
        f"{c['set'] / n:.1%}, all K slots full {c['full'] / n:.1%}"
    )
