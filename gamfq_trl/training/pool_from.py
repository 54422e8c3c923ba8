"""Other runs' snapshots as fixed opponent-pool members (``train.pool_from``).

A self-play lineage learns to exploit its own partner: predator-prey prey trained with their
own predators keep more prey alive against those predators than the ``scripted`` prey do, and
fewer against another seed's or the ``scripted`` predators (docs/learning.md, "Against
whom"). ``train.pool_from`` puts the policies of other lineages into the opponent pool, so a
group also plays (and learns against) opponents it did not grow up with::

    python scripts/train.py env=predator_prey seed=2 train.pool_probability=0.5 \\
        'train.pool_from=[runs/pp_1200/gamfq_s0, runs/pp_1200/gamfq_s1/checkpoints/ep01200.pt]'

Each entry is a checkpoint file or a run directory (all of its ``checkpoints/epNNNNN.pt``
snapshots). Every group of every checkpoint joins the pool, played with the weights its run
plays with (``train.eval_weights`` of that run: the target network by default). The runs must
be of this run's task and algorithm with the same network shapes; anything else is a
one-line ``ValueError`` before training starts.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from gamfq_trl.algorithms import GroupAgent
from gamfq_trl.training.checkpoint import CHECKPOINT_DIR, load_agents, read_checkpoint
from gamfq_trl.training.weights import has_target_weights, load_target_weights, snapshot_files

__all__ = ["pool_checkpoints", "pool_members"]


def pool_checkpoints(entries: Sequence[str | Path]) -> list[Path]:
    """The checkpoint files behind ``train.pool_from``: a ``.pt`` file as is, a run
    directory's ``checkpoints/epNNNNN.pt`` snapshots in episode order. Raises a one-line
    ``ValueError`` naming an entry that is neither."""
    files: list[Path] = []
    for entry in entries:
        path = Path(entry)
        if path.is_file():
            files.append(path)
            continue
        found = snapshot_files(path / CHECKPOINT_DIR) if path.is_dir() else []
        if not found:
            raise ValueError(
                f"train.pool_from has {str(entry)!r}: expected a .pt checkpoint or a run "
                f"directory with {CHECKPOINT_DIR}/epNNNNN.pt snapshots"
            )
        files.extend(found)
    return files


def pool_members(
    files: Sequence[Path],
    build_agents: Callable[[], dict[str, GroupAgent]],
    task: str,
    algo: str,
) -> dict[str, list[dict[str, Any]]]:
    """Group -> the acting-policy states of ``files`` (each loaded into agents made by
    ``build_agents``, shaped as this run's, then switched to its run's ``eval_weights``).

    Raises a one-line ``ValueError`` for a checkpoint of another task or algorithm, or whose
    networks do not fit this run's."""
    members: dict[str, list[dict[str, Any]]] = {}
    agents = build_agents() if files else {}
    for path in files:
        state = read_checkpoint(path)
        config = state.get("config", {})
        theirs = (config.get("env", {}).get("task"), config.get("algo", {}).get("name"))
        if theirs != (task, algo):
            raise ValueError(
                f"train.pool_from: {path} is a {theirs[1]} run on {theirs[0]}; this run "
                f"trains {algo} on {task}"
            )
        try:
            load_agents(state, agents, optimizers=False)
        except RuntimeError as err:  # load_state_dict: missing keys or other shapes
            first = str(err).strip().splitlines()[-1].strip()
            raise ValueError(
                f"train.pool_from: {path}'s networks do not fit this run's ({first})"
            ) from None
        weights = config.get("train", {}).get("eval_weights", "online")  # older runs: online
        if weights == "target" and all(has_target_weights(a) for a in agents.values()):
            load_target_weights(agents)
        for g, agent in agents.items():
            policy_state = agent.policy.state_dict()
            members.setdefault(g, []).append(
                {k: v.detach().clone() for k, v in policy_state.items()}
            )
    return members
