"""Per-episode statistics from collected batches: team rewards, kills, survivors, length,
attack accuracy and reach use."""

from __future__ import annotations

import gzip
import json
from pathlib import Path
from typing import Any

import numpy as np
from tensordict import TensorDictBase

from gamfq_trl.evaluation.attacks import AttackSpec, attack_counts, attack_rates, attack_specs

ATTACK_COUNT_KEYS = ("attacks", "attack_hits", "reach_steps")
"""Per-group count keys of a record, in :class:`~gamfq_trl.evaluation.attacks.AttackCounts`
order."""


class EpisodeTracker:
    """Accumulates per-world team rewards across collector batches and emits one record per
    finished episode.

    A record holds ``length`` and, for each group ``g``: ``g/reward`` (sum over agents and
    steps), ``g/survivors`` (alive at the end), ``g/kills`` (enemies that died; with two
    groups the other one). For each group with an :class:`AttackSpec` in ``specs`` (not
    prey) also ``g/attacks``, ``g/attack_hits``, ``g/reach_steps`` (counts over the episode,
    see :func:`~gamfq_trl.evaluation.attacks.attack_counts`) and the rates
    ``g/attack_accuracy`` and ``g/reach_use`` (left out when their denominator is zero).
    """

    def __init__(
        self,
        groups: tuple[str, ...],
        n_agents: dict[str, int],
        num_envs: int,
        specs: dict[str, AttackSpec] | None = None,
    ):
        self.groups = groups
        self.n_agents = n_agents
        self.specs = dict(specs or {})
        self.reward = {g: np.zeros(num_envs) for g in groups}
        self.counts = {g: np.zeros((num_envs, 3), dtype=np.int64) for g in self.specs}
        self.length = np.zeros(num_envs, dtype=np.int64)

    @classmethod
    def from_env(cls, env: Any) -> EpisodeTracker:
        """A tracker for the groups, agent counts, worlds and attack tables of ``env``."""
        return cls(env.group_names, env.n_agents, env.num_envs, attack_specs(env))

    def _attack_counts(self, batch: TensorDictBase) -> dict[str, np.ndarray]:
        """Per group with attacks: counts ``[num_envs, T, 3]`` of each step of ``batch``."""
        out = {}
        for g, spec in self.specs.items():
            counts = attack_counts(batch, spec)
            out[g] = np.stack([c.reshape(batch.shape).cpu().numpy() for c in counts], -1)
        return out

    def _attack_record(self, b: int) -> dict[str, Any]:
        """The attack keys of world ``b``'s finished episode; resets its counters."""
        rec: dict[str, Any] = {}
        for g, c in self.counts.items():
            rec.update({f"{g}/{k}": int(v) for k, v in zip(ATTACK_COUNT_KEYS, c[b], strict=True)})
            rec.update({f"{g}/{k}": v for k, v in attack_rates(*c[b].tolist()).items()})
            c[b] = 0
        return rec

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
        attack = self._attack_counts(batch)
        records = []
        for t in range(batch.shape[1]):
            for g in self.groups:
                self.reward[g] += rewards[g][:, t]
            for g, c in attack.items():
                self.counts[g] += c[:, t]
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
                rec.update(self._attack_record(b))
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


EPISODE_LOG = "episodes.jsonl"
"""The episode log training writes (and appends to on resume) in its run directory."""
EPISODE_LOG_GZ = EPISODE_LOG + ".gz"
"""The gzip-compressed copy of it kept in git (``results/reproduction/.../runs``)."""


def find_episode_log(path: str | Path) -> Path | None:
    """The episode log of ``path`` or ``None``: ``path`` itself when it is a file; else, for
    a run directory, its ``episodes.jsonl`` or, failing that, its ``episodes.jsonl.gz``; for
    a missing ``X.jsonl`` (``X.jsonl.gz``), the file of the other name beside it."""
    path = Path(path)
    if path.is_file():
        return path
    if path.name.endswith(".jsonl"):
        candidates = [path.with_name(path.name + ".gz")]
    elif path.name.endswith(".jsonl.gz"):
        candidates = [path.with_name(path.name[: -len(".gz")])]
    else:
        candidates = [path / EPISODE_LOG, path / EPISODE_LOG_GZ]
    return next((p for p in candidates if p.is_file()), None)


def episode_log_path(path: str | Path) -> Path:
    """:func:`find_episode_log`, raising a one-line :class:`FileNotFoundError` naming the
    paths looked at when there is none."""
    found = find_episode_log(path)
    if found is None:
        path = Path(path)
        if path.name.endswith(".jsonl"):
            names = [path, path.with_name(path.name + ".gz")]
        elif path.name.endswith(".jsonl.gz"):
            names = [path.with_name(path.name[: -len(".gz")]), path]
        else:
            names = [path / EPISODE_LOG, path / EPISODE_LOG_GZ]
        raise FileNotFoundError(f"no episode log: neither {names[0]} nor {names[1]} exists")
    return found


def read_episode_lines(path: str | Path) -> list[Any]:
    """Every JSON value of an episode log, in file order (repeats included): ``path`` is a
    run directory or a log file, plain or gzip (see :func:`episode_log_path`). Blank lines
    are skipped, and so is a last line that does not parse (a run killed mid-write); a bad
    line before it raises a one-line :class:`ValueError` naming the file and line."""
    path = episode_log_path(path)
    try:
        if path.name.endswith(".gz"):
            with gzip.open(path, "rt", encoding="utf-8") as f:
                lines = f.read().splitlines()
        else:
            lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, EOFError, UnicodeDecodeError) as err:
        raise ValueError(f"{path}: unreadable episode log ({err})") from None
    while lines and not lines[-1].strip():
        lines.pop()
    out = []
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError as err:
            if i == len(lines) - 1:
                break  # cut by a kill mid-write (training drops it when it resumes)
            raise ValueError(f"{path}:{i + 1}: not a JSON line ({err})") from None
    return out


def read_episode_log(path: str | Path) -> list[dict[str, Any]]:
    """The records of an episode log in episode order, later lines winning for a repeated
    episode: ``path`` is a run directory (its ``episodes.jsonl``, else
    ``episodes.jsonl.gz``) or a log file, plain or gzip; a truncated last line is skipped
    (see :func:`read_episode_lines`)."""
    by_episode: dict[int, dict[str, Any]] = {}
    for rec in read_episode_lines(path):
        by_episode[int(rec["episode"])] = rec
    return [by_episode[k] for k in sorted(by_episode)]
