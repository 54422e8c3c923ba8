"""Round-robin tournaments: every pair of entries plays a face-off on one task.

Two kinds of numbers come out:

* **The paper's ELO** (Eq. 24-25, K = 32, :func:`~gamfq_trl.evaluation.stats.paper_elo_match`)
  in the layout of its Tables 2-4: per pair of algorithms two rows, ``X-1 vs Y-2`` (X plays
  group 1 = group A, the first half of the rounds) and ``X-2 vs Y-1`` (the swapped half),
  each with the two "ELO scores". Reading (NOTES section 6): the paper puts the teams'
  *total rewards* where ratings go, updates them once with K = 32 against the round's
  result and averages over the rounds, so a score is the mean team reward nudged by at most
  32 -- comparable with the paper's tables, but not a rating. Seeds of an algorithm are
  pooled (all rounds between runs of X and runs of Y).
* **Bradley-Terry Elo ratings** (:func:`~gamfq_trl.evaluation.stats.bootstrap_ratings`) from
  the round outcomes, with bootstrap 95% intervals, per run and per algorithm (seeds
  pooled; rounds between two runs of the same algorithm are left out of the latter).
* **Per algorithm, intervals over training seeds** (:func:`seed_bootstrap_ratings`): each
  replicate redraws every algorithm's runs with replacement, so the interval says how far
  the rating would move with other seeds, not only with other rounds.
"""

from __future__ import annotations

import itertools
import json
import multiprocessing
import os
from collections import Counter
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from .faceoff import DEFAULT_PP_RULE, FaceoffResult, faceoff, load_faceoff_json
from .runs import LoadedRun, check_same_task, load_run
from .stats import (
    PredatorPreyRule,
    bootstrap_ratings,
    bradley_terry,
    paper_elo_match,
)

__all__ = [
    "Tournament",
    "load_tournament_json",
    "paper_elo_rows",
    "play_in_processes",
    "rating_tables",
    "play_round_robin",
    "round_robin",
    "seed_bootstrap_ratings",
    "tournament_from_matches",
]

ALGO_NAMES = {
    "gamfq": "GAMFQ",
    "mfq": "MFQ",
    "mfac": "MFAC",
    "pomfq": "POMFQ(FOR)",
    "iql": "IQL",
    "gamfq_random_gate": "GAMFQ(random gate)",
    "gamfq_paper_gate": "GAMFQ(paper gate)",  # algo.gate=paper, a variant folder of the study
    "random": "Random",
    "chaser": "Chaser",
    "scripted": "Scripted",
}
"""Display names of the algorithms, as the paper writes them."""


PAPER_ORDER = ("gamfq", "pomfq", "mfq", "mfac")
"""Row order of the paper's Tables 2-4 (other algorithms follow in order of appearance)."""


def display(algo: str) -> str:
    """The paper's name of ``algo`` (``gamfq`` -> ``GAMFQ``); unknown names upper-cased."""
    return ALGO_NAMES.get(algo, algo.upper())


def paper_elo_rows(matches: list[FaceoffResult], k: float = 32.0) -> list[dict[str, Any]]:
    """The paper's Tables 2-4: per algorithm pair two rows (``X-1``/``Y-2``, ``X-2``/``Y-1``).

    Rounds of all matches between runs of the two algorithms are pooled; in each half the
    paper's ELO (:func:`paper_elo_match`) of the two sides is computed over that half's
    rounds. Pairs of the same algorithm are skipped. Each row holds ``pair``, ``algo1``,
    ``algo2``, ``group1`` (1 or 2: algorithm 1's group), ``elo1``, ``elo2`` and ``rounds``.
    """
    pooled: dict[tuple[str, str], dict[int, list[tuple[float, float, str]]]] = {}
    order: list[str] = list(PAPER_ORDER)
    for m in matches:
        for a in (m.algo1, m.algo2):
            if a not in order:
                order.append(a)
    for m in matches:
        if m.algo1 == m.algo2:
            continue
        flip = order.index(m.algo1) > order.index(m.algo2)
        key = (m.algo2, m.algo1) if flip else (m.algo1, m.algo2)
        halves = pooled.setdefault(key, {1: [], 2: []})
        for r in m.records:
            res = {"win": "a", "loss": "b", "draw": "draw"}[r["side1_result"]]
            r1, r2 = float(r["side1_reward"]), float(r["side2_reward"])
            group1 = 1 if r["half"] == 1 else 2  # group of side 1 in this round
            if flip:  # see the round from side 2
                r1, r2 = r2, r1
                res = {"a": "b", "b": "a", "draw": "draw"}[res]
                group1 = 3 - group1
            halves[group1].append((r1, r2, res))
    rows = []
    ranked = sorted(pooled.items(), key=lambda kv: (order.index(kv[0][0]), order.index(kv[0][1])))
    for (a1, a2), halves in ranked:
        for group1 in (1, 2):
            rs = halves[group1]
            if not rs:
                continue
            e1, e2 = paper_elo_match([x[0] for x in rs], [x[1] for x in rs], [x[2] for x in rs], k)
            rows.append(
                {
                    "pair": f"{display(a1)} vs {display(a2)}",
                    "algo1": a1,
                    "algo2": a2,
                    "group1": group1,
                    "elo1": e1,
                    "elo2": e2,
                    "rounds": len(rs),
                }
            )
    return rows


def _results(matches: list[FaceoffResult], by: str) -> tuple[list[str], list[tuple]]:
    names: list[str] = []
    results: list[tuple[str, str, str]] = []
    for m in matches:
        a, b = (m.side1, m.side2) if by == "run" else (m.algo1, m.algo2)
        for n in (a, b):
            if n not in names:
                names.append(n)
        if a == b:
            continue
        results.extend((a, b, o) for o in m.outcomes())
    return names, results


def seed_bootstrap_ratings(
    matches: list[FaceoffResult], n_boot: int = 200, seed: int = 0, level: float = 0.95
) -> list[dict[str, Any]]:
    """Bradley-Terry Elo per algorithm with bootstrap intervals over training seeds.

    The point estimate is the per-algorithm fit of :func:`rating_tables` (every run once).
    Each of the ``n_boot`` replicates draws, for every algorithm, as many of its runs as it
    has, with replacement, and refits on the rounds between the drawn runs (a pair whose runs
    were drawn ``k1`` and ``k2`` times counts ``k1 * k2`` times; rounds between runs of the
    same algorithm are left out, as in the pooled table). A fixed opponent is one "seed".
    With one run per algorithm the interval collapses to the point: more seeds are needed
    before it says anything. In a partial round-robin a replicate can leave an algorithm
    without games (its drawn runs played none of the others' drawn runs): such a replicate
    is fitted on the algorithms it holds, re-centred on their point ratings, and says nothing
    about the missing one (``replicates`` counts the replicates that rated an algorithm).

    Returns rows ``name``, ``rating``, ``low``, ``high``, ``seeds`` (runs of the algorithm),
    ``replicates``, best first; ``[]`` with fewer than two algorithms. An algorithm with no
    rounds against another algorithm has no row.
    """
    runs_of: dict[str, list[str]] = {}
    for m in matches:
        for run, algo in ((m.side1, m.algo1), (m.side2, m.algo2)):
            runs = runs_of.setdefault(algo, [])
            if run not in runs:
                runs.append(run)
    algos = list(runs_of)
    if len(algos) < 2:
        return []
    per_match = [
        (m.side1, m.side2, m.algo1, m.algo2, [(m.algo1, m.algo2, o) for o in m.outcomes()])
        for m in matches
        if m.algo1 != m.algo2
    ]

    def fit(drawn: Counter) -> tuple[dict[str, float], list[set[str]]]:
        """Ratings of the algorithms with games among the drawn runs, and their groups
        connected by games (only gaps within a group are identified)."""
        results: list[tuple[str, str, str]] = []
        groups: list[set[str]] = []
        for r1, r2, a1, a2, rounds in per_match:
            if not rounds or not drawn[r1] * drawn[r2]:
                continue
            results += rounds * (drawn[r1] * drawn[r2])
            joined = [g for g in groups if a1 in g or a2 in g]
            groups = [g for g in groups if g not in joined] + [set().union({a1, a2}, *joined)]
        # An algorithm without games would sit at the table's centre and pull the
        # percentiles towards it (a partial round-robin leaves such holes): leave it out.
        played = sorted(set().union(*groups), key=algos.index)
        return (bradley_terry(played, results) if played else {}), groups

    point, _ = fit(Counter(r for runs in runs_of.values() for r in runs))
    rng = np.random.default_rng(seed)
    samples = np.full((n_boot, len(algos)), np.nan)
    for b in range(n_boot):
        drawn: Counter = Counter()
        for runs in runs_of.values():
            drawn.update(runs[i] for i in rng.integers(0, len(runs), size=len(runs)))
        r, groups = fit(drawn)
        # Centre each connected group of the replicate on its point ratings, so that a
        # replicate missing an algorithm (or split in two) does not shift the others.
        for g in groups:
            shift = np.mean([point[a] for a in g]) - np.mean([r[a] for a in g])
            for a in g:
                samples[b, algos.index(a)] = r[a] + shift
    seen = (~np.isnan(samples)).sum(axis=0)
    rows = []
    for i, a in enumerate(algos):
        if a not in point:  # no rounds against another algorithm at all
            continue
        col = samples[~np.isnan(samples[:, i]), i]
        qs = (100.0 * (1.0 - level) / 2.0, 100.0 * (1.0 + level) / 2.0)
        low, high = np.percentile(col, qs) if col.size else (np.nan, np.nan)
        rows.append(
            {
                "name": a,
                "rating": point[a],
                "low": float(low),
                "high": float(high),
                "seeds": len(runs_of[a]),
                "replicates": int(seen[i]),
            }
        )
    return sorted(rows, key=lambda r: -r["rating"])


def rating_tables(
    matches: list[FaceoffResult], n_boot: int = 200, seed: int = 0
) -> dict[str, list[dict[str, Any]]]:
    """Bradley-Terry Elo with bootstrap 95% intervals, ``{"run": [...], "algo": [...],
    "algo_seeds": [...]}`` (the last: intervals over training seeds,
    :func:`seed_bootstrap_ratings`).

    Rows hold ``name``, ``rating``, ``low``, ``high``, ``rounds`` (rounds played; ``seeds``
    in ``algo_seeds``), sorted by rating (best first). Ratings are centred on a mean of 1000
    within each table.
    """
    out: dict[str, list[dict[str, Any]]] = {}
    for by in ("run", "algo"):
        names, results = _results(matches, by)
        if len(names) < 2 or not results:
            out[by] = []
            continue
        ratings = bootstrap_ratings(names, results, n_boot=n_boot, seed=seed)
        played = {n: sum(1 for a, b, _ in results if n in (a, b)) for n in names}
        rows = [
            {"name": n, "rating": r.rating, "low": r.low, "high": r.high, "rounds": played[n]}
            for n, r in ratings.items()
        ]
        out[by] = sorted(rows, key=lambda r: -r["rating"])
    out["algo_seeds"] = seed_bootstrap_ratings(matches, n_boot=n_boot, seed=seed)
    return out


@dataclass
class Tournament:
    """A finished round-robin: its matches and the tables computed from them.

    Attributes:
        task: the task; ``rule``: predator-prey winner rule (``None`` for battle tasks).
        entries: labels of the entries, in input order; ``algos``: label -> algorithm.
        matches: one :class:`FaceoffResult` per pair.
        paper_elo: rows of :func:`paper_elo_rows`.
        ratings: :func:`rating_tables` output.
    """

    task: str
    rule: str | None
    entries: list[str]
    algos: dict[str, str]
    matches: list[FaceoffResult] = field(default_factory=list)
    paper_elo: list[dict[str, Any]] = field(default_factory=list)
    ratings: dict[str, list[dict[str, Any]]] = field(default_factory=dict)

    def win_matrix(self) -> dict[str, dict[str, str]]:
        """``m[row][col]`` = row's wins-draws-losses against col, as text."""
        m: dict[str, dict[str, str]] = {e: {} for e in self.entries}
        for r in self.matches:
            s = r.summary()
            m[r.side1][r.side2] = f"{s['wins']}-{s['draws']}-{s['losses']}"
            m[r.side2][r.side1] = f"{s['losses']}-{s['draws']}-{s['wins']}"
        return m

    def to_markdown(self) -> str:
        """The tables as Markdown: paper ELO, Bradley-Terry (algorithms, runs), wins."""
        rule = f", predator-prey rule `{self.rule}`" if self.rule else ""
        rounds = self.matches[0].rounds if self.matches else 0
        lines = [
            f"## Round-robin on `{self.task}` ({len(self.entries)} entries, "
            f"{rounds} rounds per pair, sides swapped halfway{rule})",
            "",
        ]
        n_pairs = len(self.entries) * (len(self.entries) - 1) // 2
        if len(self.matches) < n_pairs:
            lines += [
                f"**{len(self.matches)} of {n_pairs} pairs played**; the ratings come from "
                "those (`-` in the win matrix: not played).",
                "",
            ]
        lines += [
            "### Paper ELO score (Eq. 24-25, K = 32; layout of the paper's Tables 2-4)",
            "",
            "Team total rewards stand in for ratings (as in the paper): each score is the mean "
            "over a half's rounds of the reward updated once by K (S - E), so it reads as a "
            "mean team reward nudged by at most 32, not as a rating. `X-1` plays group 1 "
            "(first group); seeds are pooled.",
            "",
            "| Task | Algorithm1 | Algorithm2 | ELO Score1 | ELO Score2 | rounds |",
            "|---|---|---|---:|---:|---:|",
        ]
        last_pair = None
        for r in self.paper_elo:
            g1, g2 = r["group1"], 3 - r["group1"]
            e1, e2 = f"{r['elo1']:.0f}", f"{r['elo2']:.0f}"
            if r["elo1"] > r["elo2"]:
                e1 = f"**{e1}**"
            elif r["elo2"] > r["elo1"]:
                e2 = f"**{e2}**"
            pair = r["pair"] if r["pair"] != last_pair else ""
            last_pair = r["pair"]
            lines.append(
                f"| {pair} | {display(r['algo1'])}-{g1} | {display(r['algo2'])}-{g2} "
                f"| {e1} | {e2} | {r['rounds']} |"
            )
        for by, title in (("algo", "algorithm (seeds pooled)"), ("run", "run")):
            lines += [
                "",
                f"### Bradley-Terry Elo per {title}, bootstrap 95% interval",
                "",
                "| rank | name | Elo | 95% interval | rounds |",
                "|---:|---|---:|---|---:|",
            ]
            for i, r in enumerate(self.ratings.get(by, []), 1):
                name = display(r["name"]) if by == "algo" else f"`{r['name']}`"
                lines.append(
                    f"| {i} | {name} | {r['rating']:.0f} | {r['low']:.0f} .. {r['high']:.0f} "
                    f"| {r['rounds']} |"
                )
        if self.ratings.get("algo_seeds"):
            lines += [
                "",
                "### Bradley-Terry Elo per algorithm, bootstrap 95% interval over training seeds",
                "",
                "Each replicate redraws every algorithm's runs with replacement; with one run "
                "the interval is a point. A replicate whose drawn runs of an algorithm played "
                "none of the other drawn runs says nothing about it ('rated in': replicates "
                "that did).",
                "",
                "| rank | name | Elo | 95% interval over seeds | seeds | rated in |",
                "|---:|---|---:|---|---:|---:|",
            ]
            for i, r in enumerate(self.ratings["algo_seeds"], 1):
                lines.append(
                    f"| {i} | {display(r['name'])} | {r['rating']:.0f} | {r['low']:.0f} .. "
                    f"{r['high']:.0f} | {r['seeds']} | {r.get('replicates', '-')} |"
                )
        wm = self.win_matrix()
        idx = {e: i + 1 for i, e in enumerate(self.entries)}
        lines += [
            "",
            "### Wins-draws-losses of the row entry against the column entry",
            "",
            "| # | entry | " + " | ".join(str(idx[e]) for e in self.entries) + " |",
            "|---:|---|" + "---|" * len(self.entries),
        ]
        for e in self.entries:
            cells = [wm[e].get(o, "-") for o in self.entries]
            lines.append(f"| {idx[e]} | `{e}` | " + " | ".join(cells) + " |")
        return "\n".join(lines) + "\n"

    def to_dict(
        self, match_dir: str | Path | None = None, base: str | Path = "."
    ) -> dict[str, Any]:
        """JSON-able data: tables, and every match with its records. With ``match_dir`` (a
        round-robin's cache, ``save_dir``), a match cached there is written as a reference
        (``side1``, ``side2``, ``rounds`` and the cache file's path relative to ``base``)
        instead of a second copy of its per-round records."""
        matches = []
        for m in self.matches:
            cached = Path(match_dir) / pair_cache_name(m.side1, m.side2) if match_dir else None
            if cached is not None and cached.is_file():
                rel = os.path.relpath(cached, base)
                matches.append(
                    {"side1": m.side1, "side2": m.side2, "rounds": m.rounds, "file": rel}
                )
            else:
                matches.append(m.to_dict())
        return {
            "task": self.task,
            "rule": self.rule,
            "entries": self.entries,
            "algos": self.algos,
            "paper_elo": self.paper_elo,
            "ratings": self.ratings,
            "matches": matches,
        }

    def write(
        self, out: str | Path, stem: str = "round_robin", match_dir: str | Path | None = None
    ) -> tuple[Path, Path]:
        """Write ``<out>/<stem>.md`` and ``<out>/<stem>.json``; returns both paths.
        ``match_dir``: the matches cached there are referenced, not repeated
        (:meth:`to_dict`; :func:`load_tournament_json` reads them back)."""
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        md, js = out / f"{stem}.md", out / f"{stem}.json"
        md.write_text(self.to_markdown())
        js.write_text(json.dumps(self.to_dict(match_dir, base=out), indent=1))
        return md, js


def load_tournament_json(path: str | Path) -> Tournament:
    """Read a JSON written by :meth:`Tournament.write` back (matches written as references
    are read from their cache files, relative to ``path``'s folder)."""
    path = Path(path)
    d = json.loads(path.read_text())
    names = set(FaceoffResult.__dataclass_fields__)
    matches = [
        load_faceoff_json(path.parent / m["file"])
        if "file" in m
        else FaceoffResult(**{k: v for k, v in m.items() if k in names})
        for m in d["matches"]
    ]
    return Tournament(
        task=d["task"],
        rule=d["rule"],
        entries=d["entries"],
        algos=d["algos"],
        matches=matches,
        paper_elo=d["paper_elo"],
        ratings=d["ratings"],
    )


def _unique_labels(sides: list[LoadedRun]) -> None:
    seen: dict[str, int] = {}
    for s in sides:
        n = seen.get(s.label, 0)
        seen[s.label] = n + 1
        if n:
            s.label = f"{s.label}#{n + 1}"


def pair_cache_name(label1: str, label2: str) -> str:
    """The file name under which :func:`round_robin` caches the match ``label1`` v ``label2``."""
    safe = lambda x: x.replace("/", "_").replace(" ", "_")  # noqa: E731
    return f"faceoff_{safe(label1)}__{safe(label2)}.json"


def _cached_match(
    save_dir: str | Path | None, label1: str, label2: str, rounds: int
) -> FaceoffResult | None:
    """The cached match ``label1`` v ``label2`` of ``rounds`` rounds, or None."""
    path = Path(save_dir) / pair_cache_name(label1, label2) if save_dir is not None else None
    if path is None or not path.is_file():
        return None
    m = load_faceoff_json(path)
    ok = m.side1 == label1 and m.side2 == label2 and m.rounds == rounds
    return m if ok else None


_WORKER_SIDES: list[LoadedRun | str] = []  # the forked workers' copy of the entries


def _play_pair(i: int, j: int, opts: dict[str, Any]) -> FaceoffResult:
    import torch

    torch.set_num_threads(1)
    return faceoff(_WORKER_SIDES[i], _WORKER_SIDES[j], **opts)


def play_in_processes(
    sides: list[LoadedRun | str], todo: list[tuple[int, int]], opts: dict[str, Any], jobs: int
) -> Iterator[tuple[tuple[int, int], FaceoffResult]]:
    """Play ``faceoff(sides[i], sides[j], **opts)`` for every ``(i, j)`` of ``todo`` in
    ``jobs`` forked worker processes (one torch thread each; the loaded networks are
    inherited, not pickled) and yield ``((i, j), match)`` as they finish. ``sides`` entries
    are loaded runs or fixed opponents (``"scripted"``, ...)."""
    global _WORKER_SIDES
    _WORKER_SIDES = sides
    ctx = multiprocessing.get_context("fork")
    try:
        with ProcessPoolExecutor(max_workers=jobs, mp_context=ctx) as pool:
            futures = {pool.submit(_play_pair, i, j, opts): (i, j) for i, j in todo}
            for fut in as_completed(futures):
                yield futures[fut], fut.result()
    finally:
        _WORKER_SIDES = []


def play_round_robin(
    entries: list[str | Path | LoadedRun],
    rounds: int = 1000,
    num_envs: int = 8,
    seed: int = 0,
    which: str = "final",
    task: str | None = None,
    task_options: dict[str, Any] | None = None,
    rule: PredatorPreyRule = DEFAULT_PP_RULE,
    progress: bool = True,
    save_dir: str | Path | None = None,
    jobs: int = 1,
) -> tuple[list[LoadedRun], str, list[FaceoffResult]]:
    """Play (or take from ``save_dir``'s cache) every pair of ``entries``, without rating.

    Returns the loaded sides, their common task and one match per pair in
    ``itertools.combinations`` order. :func:`round_robin` is this plus the rating tables;
    callers that rate from their own set of matches (e.g. ``reproduce.py evaluate
    --play-missing``, which adds the cached pairs of runs no longer here) call this one and
    skip a bootstrap they would discard.
    """
    if jobs < 1:
        raise ValueError(f"jobs={jobs}: need >= 1")
    if jobs > 1 and save_dir is None:
        raise ValueError("jobs > 1 needs save_dir (the workers return their matches through it)")
    sides = [e if isinstance(e, LoadedRun) else load_run(e, which) for e in entries]
    if len(sides) < 2:
        raise ValueError(f"a round-robin needs >= 2 entries, got {len(sides)}")
    task = check_same_task(*sides, task=task)
    _unique_labels(sides)
    pairs = list(itertools.combinations(range(len(sides)), 2))
    opts = dict(
        task_options=task_options,
        rounds=rounds,
        num_envs=num_envs,
        seed=seed,
        which=which,
        progress=False,
        task=task,
        rule=rule,
    )
    cached = {
        (i, j): _cached_match(save_dir, sides[i].label, sides[j].label, rounds) for i, j in pairs
    }
    todo = [p for p in pairs if cached[p] is None]
    bar = tqdm(total=len(pairs), desc="round-robin", disable=not progress)
    bar.update(len(pairs) - len(todo))
    if jobs > 1 and len(todo) > 1:
        for (i, j), m in play_in_processes(sides, todo, opts, jobs):
            m.to_json(Path(save_dir) / pair_cache_name(sides[i].label, sides[j].label))
            cached[(i, j)] = m
            bar.set_postfix_str(f"{sides[i].label} v {sides[j].label}")
            bar.update()
    for i, j in todo:
        if cached[(i, j)] is not None:  # played by the worker processes above
            continue
        # another process on the same cache (a second `evaluate` on the other core) may have
        # played this pair since the list was drawn up: look again before playing
        cached[(i, j)] = _cached_match(save_dir, sides[i].label, sides[j].label, rounds)
        if cached[(i, j)] is not None:
            bar.update()
            continue
        bar.set_postfix_str(f"{sides[i].label} v {sides[j].label}")
        m = faceoff(sides[i], sides[j], **opts)
        if save_dir is not None:
            m.to_json(Path(save_dir) / pair_cache_name(sides[i].label, sides[j].label))
        cached[(i, j)] = m
        bar.update()
    bar.close()
    return sides, task, [cached[p] for p in pairs]


def round_robin(
    entries: list[str | Path | LoadedRun],
    rounds: int = 1000,
    num_envs: int = 8,
    seed: int = 0,
    which: str = "final",
    task: str | None = None,
    task_options: dict[str, Any] | None = None,
    rule: PredatorPreyRule = DEFAULT_PP_RULE,
    n_boot: int = 200,
    progress: bool = True,
    save_dir: str | Path | None = None,
    jobs: int = 1,
) -> Tournament:
    """Every pair of ``entries`` (run dirs, ``random``, ``chaser``, ``scripted``) plays a face-off.

    All runs are loaded (and checked to share a task) before any round is played. With
    ``save_dir``, each match is also written as ``<save_dir>/faceoff_<label i>__<label j>.json``
    (``/`` in labels becomes ``_``) and an existing file of that name with the same rounds is
    reused instead of replayed: an interrupted tournament resumes, and one that gains entries
    replays only the new pairs (the name holds the labels, not the list positions).

    ``jobs > 1`` plays the pairs not cached in that many worker processes (forked, one torch
    thread each; a face-off's result depends only on its seed, so it is the same as in one
    process) and needs ``save_dir``, through which the results come back.
    """
    sides, task, matches = play_round_robin(
        entries,
        rounds=rounds,
        num_envs=num_envs,
        seed=seed,
        which=which,
        task=task,
        task_options=task_options,
        rule=rule,
        progress=progress,
        save_dir=save_dir,
        jobs=jobs,
    )
    return tournament_from_matches(
        matches,
        entries=[s.label for s in sides],
        algos={s.label: s.algo for s in sides},
        task=task,
        rule=rule if task == "predator_prey" else None,
        n_boot=n_boot,
        seed=seed,
    )


def tournament_from_matches(
    matches: list[FaceoffResult],
    entries: list[str],
    algos: dict[str, str],
    task: str,
    rule: str | None = None,
    n_boot: int = 200,
    seed: int = 0,
) -> Tournament:
    """The :class:`Tournament` tables of ``matches`` between ``entries`` (labels; ``algos``
    maps each to its algorithm), without playing anything.

    ``matches`` may cover only some of the pairs (e.g. the cached ones of a round-robin whose
    checkpoints are gone): the win matrix shows ``-`` for a pair not played, and the
    Bradley-Terry fits use the pairs there are, which rates every entry as long as the
    played pairs connect them all. Raises ``ValueError`` for a match between labels not in
    ``entries``.
    """
    known = set(entries)
    for m in matches:
        if m.side1 not in known or m.side2 not in known:
            raise ValueError(f"match {m.side1} v {m.side2}: not among the entries {entries}")
    return Tournament(
        task=task,
        rule=rule,
        entries=list(entries),
        algos=dict(algos),
        matches=list(matches),
        paper_elo=paper_elo_rows(matches),
        ratings=rating_tables(matches, n_boot=n_boot, seed=seed),
    )
