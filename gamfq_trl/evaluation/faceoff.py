"""Face-offs: greedy rounds between two sides, with sides swapped halfway (NOTES section 4).

In the first half of the rounds ``side1`` plays group A (the task's first group: ``red`` /
``predator``) with its group-A network and ``side2`` plays group B with its group-B network;
in the second half the roles swap. Both halves start from the same env seed, so they see the
same sequence of starting maps (a paired design). Rounds are batched over ``num_envs``
worlds of one env; each world's round is its first episode (later episodes of a world that
finished early are played out and ignored until the slowest world of the batch is done).

Each round also counts, per side, its attack actions, the hits among them and the agent-steps
with an enemy within reach (:mod:`gamfq_trl.evaluation.attacks`); the summary pools them into
``side1/side2`` ``attack_accuracy`` and ``reach_use`` (``None`` for a side that never had an
attack, e.g. prey in both halves).

Winner per round by :func:`gamfq_trl.evaluation.stats.winner`: battle tasks, more survivors
wins, ties broken by team reward (the summary counts the rounds the tie-break decided: on
Battle-Gathering a team that avoids the fight and keeps all 25 agents can win on reward
alone, so ``decisive_wins`` are the wins with more survivors); predator-prey, by default
``rule="fraction"`` (surviving fractions compared). That differs from ``stats``' default
(``"survivors"``, the reference code) because prey cannot kill: predators never die, so 40
predators beat 20 prey on raw counts in every round whatever either side does. Under ``"fraction"`` a predator team that
catches at least one prey wins, otherwise the round is a draw.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict.nn import TensorDictSequential, set_interaction_type
from tqdm.auto import tqdm

from .attacks import ATTACK_KEYS, attack_counts, attack_rates, attack_specs
from .runs import LoadedRun, check_same_task, eval_env_options, load_run
from .stats import BATTLE_TASKS, PredatorPreyRule, summarize_outcomes, wilson_interval, winner

__all__ = [
    "DEFAULT_PP_RULE",
    "FaceoffResult",
    "apply_group_radius",
    "apply_group_slot_order",
    "faceoff",
    "load_faceoff_json",
    "play_rounds",
]

DEFAULT_PP_RULE: PredatorPreyRule = "fraction"
"""Predator-prey winner rule used by face-offs unless told otherwise (see module doc)."""

SIDE_OUTCOME = {("a", 1): "win", ("b", 1): "loss", ("a", 2): "loss", ("b", 2): "win"}
COUNT_KEYS = ("attacks", "hits", "reach")
"""Per-round attack counts of each side (see :class:`.attacks.AttackCounts`)."""


@dataclass
class FaceoffResult:
    """The rounds of one face-off and their summary, seen from ``side1``.

    Attributes:
        side1, side2: display labels; ``algo1``/``algo2`` their algorithm names and
            ``path1``/``path2`` their run dirs (``None`` for fixed opponents).
        task: task name; ``rule``: predator-prey rule (``None`` for battle tasks).
        rounds: rounds played; ``seed``, ``num_envs``, ``which``: how they were played.
        env_options: the ``make_env`` options of the face-off env.
        records: one dict per round (see :func:`play_rounds` and :meth:`side_records`).
    """

    side1: str
    side2: str
    algo1: str
    algo2: str
    path1: str | None
    path2: str | None
    task: str
    rule: str | None
    rounds: int
    seed: int
    num_envs: int
    which: str
    env_options: dict[str, Any] = field(default_factory=dict)
    records: list[dict[str, Any]] = field(default_factory=list)

    def outcomes(self, half: int | None = None) -> list[str]:
        """Per-round results for side 1 (``"a"`` = side 1 won, as ``stats`` expects)."""
        rs = [r for r in self.records if half is None or r["half"] == half]
        return [{"win": "a", "loss": "b", "draw": "draw"}[r["side1_result"]] for r in rs]

    def summary(self) -> dict[str, Any]:
        """Wins/draws/losses of side 1, win rate + Wilson 95% CI, mean rewards/survivors,
        each side's pooled ``attack_accuracy`` / ``reach_use`` (``None`` if undefined) and,
        on battle tasks, :meth:`tiebreak_counts`."""
        s = summarize_outcomes(self.outcomes())
        out: dict[str, Any] = {
            "side1": self.side1,
            "side2": self.side2,
            "task": self.task,
            "rule": self.rule,
            "rounds": s.n,
            "wins": s.wins,
            "draws": s.draws,
            "losses": s.losses,
            "win_rate": s.win_rate,
            "win_low": s.low,
            "win_high": s.high,
        }
        for key in ("reward", "survivors"):
            for side in ("side1", "side2"):
                vals = [float(r[f"{side}_{key}"]) for r in self.records]
                out[f"{side}_mean_{key}"] = float(np.mean(vals)) if vals else math.nan
        for side in ("side1", "side2"):
            totals = [sum(float(r.get(f"{side}_{k}", 0)) for r in self.records) for k in COUNT_KEYS]
            rates = attack_rates(*totals)
            for key in ATTACK_KEYS:
                out[f"{side}_{key}"] = rates.get(key)
        if self.task in BATTLE_TASKS:
            out.update(self.tiebreak_counts())
        out["mean_length"] = (
            float(np.mean([r["length"] for r in self.records])) if self.records else math.nan
        )
        for half in (1, 2):
            h = summarize_outcomes(self.outcomes(half))
            out[f"half{half}"] = {
                "wins": h.wins,
                "draws": h.draws,
                "losses": h.losses,
                "n": h.n,
                "distinct_games": self.distinct_games(half),
            }
        return out

    def tiebreak_counts(self) -> dict[str, Any]:
        """Battle rounds that ended with equal survivors and were decided on team reward:
        ``tiebreak_wins`` / ``tiebreak_losses`` of side 1, ``decisive_wins`` (wins with more
        survivors) and their rate with its Wilson 95% interval over all rounds
        (``decisive_win_rate``, ``decisive_win_low``, ``decisive_win_high``).

        A team can win every tie-break without fighting: the other side's attacks on food
        and empty cells cost it reward (Battle-Gathering's ``scripted`` team ends 25 v 25
        rounds at about -300).
        """
        tied = [r for r in self.records if int(r["side1_survivors"]) == int(r["side2_survivors"])]
        tb_wins = sum(r["side1_result"] == "win" for r in tied)
        tb_losses = sum(r["side1_result"] == "loss" for r in tied)
        wins = sum(r["side1_result"] == "win" for r in self.records)
        n = len(self.records)
        low, high = wilson_interval(wins - tb_wins, n)
        return {
            "tiebreak_wins": tb_wins,
            "tiebreak_losses": tb_losses,
            "decisive_wins": wins - tb_wins,
            "decisive_win_rate": (wins - tb_wins) / n if n else math.nan,
            "decisive_win_low": low,
            "decisive_win_high": high,
        }

    def distinct_games(self, half: int | None = None) -> int:
        """How many different games the rounds were (same length, rewards and survivors).

        Greedy policies on worlds that differ only in the engine seed often replay the same
        game: rounds are still independent draws over the world seeds (so the Wilson
        interval holds for these two policies), but few distinct games mean the outcome
        hangs on a handful of situations, and the training seed matters more than N.
        """
        keys = ("length", "reward_a", "reward_b", "survivors_a", "survivors_b")
        rs = [r for r in self.records if half is None or r["half"] == half]
        return len({(r["half"], *(r.get(k) for k in keys)) for r in rs})

    def to_dict(self) -> dict[str, Any]:
        """Everything as plain JSON-able data: metadata, ``summary`` and ``records``."""
        d = dataclasses.asdict(self)
        d["summary"] = self.summary()
        return d

    def to_json(self, path: str | Path) -> Path:
        """Write :meth:`to_dict` as JSON (parents created); returns the path. The file appears
        whole or not at all (written beside it, then renamed), so a process reading a shared
        face-off cache never sees half of one."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        tmp.write_text(json.dumps(self.to_dict(), indent=1, default=_jsonable))
        os.replace(tmp, path)
        return path

    def to_csv(self, path: str | Path) -> Path:
        """Write the per-round records as CSV (parents created); returns the path."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        cols = list(self.records[0]) if self.records else ["round"]
        with open(path, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=cols)
            w.writeheader()
            w.writerows(self.records)
        return path

    def format_summary(self) -> str:
        """A small plain-text table of :meth:`summary`; the columns widen to fit the sides'
        labels (a label is never cut: ``gamfq_random_gate/...`` cut to 24 characters read as
        another algorithm)."""
        s = self.summary()
        rule = f" (predator-prey rule: {self.rule})" if self.rule else ""
        rows: list[tuple[str, str, str]] = [
            ("", "side 1", "side 2"),
            ("who", self.side1, self.side2),
            ("wins", str(s["wins"]), str(s["losses"])),
            ("draws", str(s["draws"]), str(s["draws"])),
            ("reward", f"{s['side1_mean_reward']:.2f}", f"{s['side2_mean_reward']:.2f}"),
            (
                "survivors",
                f"{s['side1_mean_survivors']:.2f}",
                f"{s['side2_mean_survivors']:.2f}",
            ),
            *(
                (key.replace("_", " "), _rate(s[f"side1_{key}"]), _rate(s[f"side2_{key}"]))
                for key in ATTACK_KEYS
            ),
        ]
        w0 = max(len(r[0]) for r in rows)
        w = max(24, *(len(r[1]) for r in rows), *(len(r[2]) for r in rows))
        lines = [f"task {self.task}{rule}, {s['rounds']} rounds, sides swapped halfway"]
        lines += [f"{a:{w0}s} {b:>{w}s} {c:>{w}s}" for a, b, c in rows]
        lines.append(
            f"side 1 win rate {s['win_rate']:.3f} (95% Wilson CI {s['win_low']:.3f}"
            f"-{s['win_high']:.3f}); mean round length {s['mean_length']:.1f}"
        )
        if "tiebreak_wins" in s:
            lines.append(
                f"decided on reward at equal survivors: {s['tiebreak_wins']} of side 1's wins, "
                f"{s['tiebreak_losses']} of its losses; decisive win rate "
                f"{s['decisive_win_rate']:.3f} ({s['decisive_win_low']:.3f}"
                f"-{s['decisive_win_high']:.3f})"
            )
        h1, h2 = s["half1"], s["half2"]
        if h1["n"] and h2["n"]:
            lines.append(
                f"side 1 wins {h1['wins']}/{h1['n']} as group A, {h2['wins']}/{h2['n']} as "
                f"group B; distinct games {h1['distinct_games']} and {h2['distinct_games']}"
            )
        return "\n".join(lines)


def _rate(value: float | None) -> str:
    return "-" if value is None else f"{value:.1%}"


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, (np.integer, np.floating)):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def load_faceoff_json(path: str | Path) -> FaceoffResult:
    """Read a JSON written by :meth:`FaceoffResult.to_json` back (``summary`` recomputed)."""
    d = json.loads(Path(path).read_text())
    names = {f.name for f in dataclasses.fields(FaceoffResult)}
    return FaceoffResult(**{k: v for k, v in d.items() if k in names})


def apply_group_radius(env: Any, radii: dict[str, int | None]) -> None:
    """Give each group of ``env`` its own neighbour radius (``None``: the task default).

    Runs trained with different ``env.radius`` (the radius ablation) observe with their own
    R in a face-off. The env has one ``radius`` option for all groups, so this calls the
    batched env's ``set_group_radius(group, radius)`` per group. Raises ``RuntimeError`` if
    the env lacks it.
    """
    want = {
        g: dataclasses.replace(env.task, radius=r).group_radius(g) if r is not None else None
        for g, r in radii.items()
    }
    want = {g: (r if r is not None else env.task.group_radius(g)) for g, r in want.items()}
    if all(env.radius.get(g) == r for g, r in want.items()):
        return
    if not hasattr(env, "set_group_radius"):
        raise RuntimeError("this env cannot use a different radius per group")
    for g, r in want.items():
        env.set_group_radius(g, r)


def apply_group_slot_order(env: Any, orders: dict[str, str | None]) -> None:
    """Give each group of ``env`` the slot order its run was trained with (``None``: the
    env's own, e.g. for fixed opponents, which read positions, not slots). Runs saved before
    the option existed observed in ``"column"`` order."""
    want = {g: o for g, o in orders.items() if o is not None}
    if all(env.slot_order.get(g) == o for g, o in want.items()):
        return
    for g, o in want.items():
        env.set_group_slot_order(g, o)


def _side_slot_order(side: LoadedRun) -> str | None:
    return None if side.is_fixed else side.env_options.get("slot_order", "column")


def _side_radius(side: LoadedRun) -> int | None:
    return None if side.is_fixed else side.env_options.get("radius")


def play_rounds(
    env: Any,
    policy: Any,
    n_rounds: int,
    task: str,
    rule: PredatorPreyRule = DEFAULT_PP_RULE,
    bar: Any = None,
    reset_hooks: list[Any] | None = None,
) -> list[dict[str, Any]]:
    """Play ``n_rounds`` greedy rounds of ``policy`` (acting for both groups) on ``env``.

    Works in batches of ``env.batch_size[0]`` worlds: reset, step (auto-resetting worlds
    that finish) until every world has finished its first episode, read each world's result
    at that first ``done``. Returns one dict per round: ``length``, ``reward_a``/``reward_b``
    (team totals over the round), ``survivors_a``/``survivors_b``, the attack counts
    ``attacks_a``, ``hits_a``, ``reach_a`` (and ``_b``; zeros for prey) and ``outcome``
    (``"a"``, ``"b"`` or ``"draw"`` from group A's view). ``reset_hooks`` are called before each
    batch (e.g. ``ScriptedPolicy.reset_state``).
    """
    base = env.base_env if hasattr(env, "base_env") else env
    ga, gb = base.group_names[:2]
    n_a, n_b = int(base.n_agents[ga]), int(base.n_agents[gb])
    B = int(base.batch_size[0])
    specs = attack_specs(base)
    records: list[dict[str, Any]] = []
    with set_interaction_type("deterministic"), torch.no_grad():
        while len(records) < n_rounds:
            for hook in reset_hooks or []:
                hook()
            td = env.reset()
            done_once = np.zeros(B, dtype=bool)
            reward = {g: np.zeros(B) for g in (ga, gb)}
            alive = {g: np.zeros(B, dtype=np.int64) for g in (ga, gb)}
            length = np.zeros(B, dtype=np.int64)
            counts = {(g, k): np.zeros(B, dtype=np.int64) for g in (ga, gb) for k in COUNT_KEYS}
            while not done_once.all():
                td = policy(td)
                td, nxt_root = env.step_and_maybe_reset(td)
                nxt = td.get("next")
                live = ~done_once
                for g in (ga, gb):
                    r = nxt.get((g, "reward")).sum((-2, -1)).reshape(B).numpy()
                    reward[g][live] += r[live]
                for g, spec in specs.items():
                    for k, c in zip(COUNT_KEYS, attack_counts(td, spec), strict=True):
                        counts[g, k][live] += c.reshape(B).numpy()[live]
                length[live] += 1
                done = nxt.get("done").reshape(B).numpy()
                new = done & live
                for g in (ga, gb):
                    alive[g][new] = nxt.get((g, "mask")).sum(-1).reshape(B).numpy()[new]
                done_once |= done
                td = nxt_root
            for b in range(min(B, n_rounds - len(records))):
                outcome = winner(
                    task,
                    int(alive[ga][b]),
                    int(alive[gb][b]),
                    float(reward[ga][b]),
                    float(reward[gb][b]),
                    n_a,
                    n_b,
                    rule=rule,
                )
                records.append(
                    {
                        "length": int(length[b]),
                        "reward_a": float(reward[ga][b]),
                        "reward_b": float(reward[gb][b]),
                        "survivors_a": int(alive[ga][b]),
                        "survivors_b": int(alive[gb][b]),
                        **{
                            f"{k}_{ab}": int(counts[g, k][b])
                            for ab, g in (("a", ga), ("b", gb))
                            for k in COUNT_KEYS
                        },
                        "outcome": outcome,
                    }
                )
                if bar is not None:
                    bar.update(1)
    return records


def _as_side(side: LoadedRun | str | Path, which: str) -> LoadedRun:
    return side if isinstance(side, LoadedRun) else load_run(side, which)


def faceoff(
    side1: LoadedRun | str | Path,
    side2: LoadedRun | str | Path,
    task_options: dict[str, Any] | None = None,
    rounds: int = 1000,
    num_envs: int = 8,
    seed: int = 0,
    which: str = "final",
    progress: bool = True,
    task: str | None = None,
    rule: PredatorPreyRule = DEFAULT_PP_RULE,
) -> FaceoffResult:
    """Play ``rounds`` greedy rounds between ``side1`` and ``side2``, swapping sides halfway.

    Sides are :class:`LoadedRun` objects or what :func:`load_run` accepts (a run dir,
    ``"random"``, ``"chaser"``, ``"scripted"``). The first ``rounds // 2`` rounds have side
    1 as group A, the rest side 2. ``task`` is needed only when both sides are fixed opponents;
    ``task_options`` override the env options (e.g. ``{"max_steps": 100}``) on top of the
    runs' own (:func:`eval_env_options`). Per-round records hold, besides the
    :func:`play_rounds` fields, ``round``, ``half``, ``side1_group``, ``side1_result``
    (``win``/``draw``/``loss``), and ``side1_/side2_`` ``reward``, ``survivors``,
    ``attacks``, ``hits`` and ``reach``.
    """
    from gamfq_trl.envs import make_env

    s1, s2 = _as_side(side1, which), _as_side(side2, which)
    task = check_same_task(s1, s2, task=task)
    if rounds < 1 or num_envs < 1:
        raise ValueError(f"rounds={rounds} and num_envs={num_envs} must be >= 1")
    opts = {**eval_env_options([s1, s2], task), **(task_options or {})}
    opts.update(num_envs=min(int(num_envs), max(1, math.ceil(rounds / 2))), seed=int(seed))
    base = make_env(task, **opts)
    ga, gb = base.group_names[:2]
    gen = torch.Generator().manual_seed(int(seed))
    halves = [(1, s1, s2, rounds // 2), (2, s2, s1, rounds - rounds // 2)]
    records: list[dict[str, Any]] = []
    bar = tqdm(total=rounds, desc=f"face-off {s1.label} v {s2.label}", disable=not progress)
    try:
        for half, side_a, side_b, n in halves:
            if n == 0:
                continue
            env, policy, hooks = pair_policy(base, side_a, side_b, gen)
            base.set_seed(int(seed))
            for rec in play_rounds(env, policy, n, task, rule, bar, hooks):
                res = rec["outcome"]
                s1_is_a = half == 1
                row = {"round": len(records), "half": half, "side1_group": ga if s1_is_a else gb}
                row.update(rec)
                row["side1_result"] = "draw" if res == "draw" else SIDE_OUTCOME[(res, half)]
                own, other = ("a", "b") if s1_is_a else ("b", "a")
                for key in ("reward", "survivors", *COUNT_KEYS):
                    row[f"side1_{key}"] = rec[f"{key}_{own}"]
                    row[f"side2_{key}"] = rec[f"{key}_{other}"]
                records.append(row)
    finally:
        bar.close()
    return FaceoffResult(
        side1=s1.label,
        side2=s2.label,
        algo1=s1.algo,
        algo2=s2.algo,
        path1=None if s1.path is None else str(s1.path),
        path2=None if s2.path is None else str(s2.path),
        task=task,
        rule=rule if task == "predator_prey" else None,
        rounds=len(records),
        seed=int(seed),
        num_envs=int(opts["num_envs"]),
        which=which,
        env_options={k: v for k, v in opts.items()},
        records=records,
    )


def pair_policy(
    base: Any, side_a: LoadedRun, side_b: LoadedRun, generator: torch.Generator
) -> tuple[Any, Any, list[Any]]:
    """``side_a`` as group A and ``side_b`` as group B of ``base``: the env with both sides'
    primers, one policy acting for both, and the ``reset_state`` hooks of stateful sides
    (scripted opponents). Applies each side's own radius to its group first."""
    ga, gb = base.group_names[:2]
    apply_group_radius(base, {ga: _side_radius(side_a), gb: _side_radius(side_b)})
    apply_group_slot_order(base, {ga: _side_slot_order(side_a), gb: _side_slot_order(side_b)})
    pol_a, prim_a = side_a.group_policy(base, ga, generator)
    pol_b, prim_b = side_b.group_policy(base, gb, generator)
    env = _transformed(base, prim_a + prim_b)
    hooks = [p.reset_state for p in (pol_a, pol_b) if hasattr(p, "reset_state")]
    return env, TensorDictSequential(pol_a, pol_b), hooks


def _transformed(base: Any, primers: list[Any]) -> Any:
    """``base`` with ``primers`` appended (clones, so that the halves do not share them;
    ``Transform.clone`` also detaches a primer from the env it may already sit on)."""
    if not primers:
        return base
    from torchrl.envs import Compose, TransformedEnv

    return TransformedEnv(base, Compose(*[p.clone() for p in primers]))


def win_interval(result: FaceoffResult) -> tuple[float, float]:
    """Wilson 95% interval of side 1's win rate."""
    s = result.summary()
    return wilson_interval(s["wins"], s["rounds"])
