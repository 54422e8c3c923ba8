"""Per-episode statistics from collected batches: team rewards, kills, survivors, length."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from tensordict import TensorDictBase


class EpisodeTracker:
    """Accumulates per-world team rewards across collector batches and emits one record per
    finished episode.

    A record holds ``length`` and, for each group ``g``: ``g/reward`` (sum over agents and
    steps), ``g/survivors`` (alive at the end), ``g/kills`` (enemies that died; with two
    groups the other one).
    """

    def __init__(self, groups: tuple[str, ...], n_agents: dict[str, int], num_envs: int):
        self.groups = groups
        self.n_agents = n_agents
        self.reward = {g: np.zeros(num_envs) for g in groups}
        self.length = np.zeros(num_envs, dtype=np.int64)

    def update(self, batch: TensorDictBase) -> list[dict[str, Any]]:
        """Consume a ``[num_envs, T]`` batch; return the records of episodes that ended."""
        nxt = batch.get("next")
        done = nxt.get("done").reshape(batch.shape).cpu().numpy()
        rewards = {
            g: nxt.get((g, "reward")).sum((-2, -1)).reshape(batch.shape).cpu().numpy()
            for g in self.groups
        }
        alive = {
            g: nxt.get((g, "mask")).sum(-1).reshape(batch.shape).cpu().numpy() for g in self.groups
        }
        records = []
        for t in range(batch.shape[1]):
            for g in self.groups:
                self.reward[g] += rewards[g][:, t]
            self.length += 1
            for b in np.flatnonzero(done[:, t]):
                rec: dict[str, Any] = {"length": int(self.length[b])}
                for g in self.groups:
                    rec[f"{g}/reward"] = float(self.reward[g][b])
                    rec[f"{g}/survivors"] = int(alive[g][b, t])
                for g in self.groups:
                    others = [o for o in self.groups if o != g]
                    rec[f"{g}/kills"] = int(
                        sum(self.n_agents[o] - rec[f"{o}/survivors"] for o in others)
                    )
                    self.reward[g][b] = 0.0
                self.length[b] = 0
                records.append(rec)
        return records


class EpisodeLog:
    """Appends one JSON line per episode to ``<run dir>/episodes.jsonl`` whatever the logger
    (the evaluation report reads it). Appending keeps the history of a resumed run."""

    def __init__(self, path: Path):
        self.file = open(path, "a", buffering=1)  # noqa: SIM115 - closed by close()

    def write(self, record: dict[str, Any]) -> None:
        """Write one episode record."""
        self.file.write(json.dumps(record) + "\n")

    def close(self) -> None:
        """Close the file."""
        self.file.close()


def read_episode_log(path: str | Path) -> list[dict[str, Any]]:
    """The records of an ``episodes.jsonl`` (later lines win for a repeated episode)."""
    by_episode: dict[int, dict[str, Any]] = {}
    with open(path) as f:
        for line in f:
            if line.strip():
                rec = json.loads(line)
                by_episode[int(rec["episode"])] = rec
    return [by_episode[k] for k in sorted(by_episode)]
