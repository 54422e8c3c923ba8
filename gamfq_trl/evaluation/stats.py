"""Evaluation statistics: win rules, confidence intervals and ratings (numpy only).

Outcomes are always seen from side ``"a"`` (group A of a face-off round): a round ends in
``"a"`` (A wins), ``"b"`` (B wins) or ``"draw"``. Scores are the chess convention
``S = 1`` (win), ``0.5`` (draw), ``0`` (loss).

Three kinds of numbers live here:

* win rates with Wilson intervals (:func:`wilson_interval`, :func:`summarize_outcomes`);
* the paper's "ELO score" (:func:`paper_elo`, :func:`paper_elo_match`), reproduced exactly so
  the paper's tables can be compared, although it is not a rating (see its docstring);
* a real rating from match outcomes (:func:`bradley_terry`, :func:`bootstrap_ratings`).
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence
from typing import Literal, NamedTuple

import numpy as np

Outcome = Literal["a", "b", "draw"]
"""The result of one round, from the point of view of side A."""

PredatorPreyRule = Literal["survivors", "fraction"]
"""How a predator-prey round is decided (see :func:`predator_prey_winner`)."""

ELO_SCALE = 400.0 / math.log(10.0)
"""Elo points per natural-log unit of strength: a 400-point gap means 10:1 odds."""

BATTLE_TASKS = ("battle", "battle_gathering", "multibattle")
PREDATOR_PREY_TASKS = ("predator_prey",)

__all__ = [
    "ELO_SCALE",
    "Outcome",
    "OutcomeSummary",
    "PredatorPreyRule",
    "RatingInterval",
    "battle_winner",
    "bootstrap_ratings",
    "bradley_terry",
    "outcome_score",
    "paper_elo",
    "paper_elo_match",
    "predator_prey_winner",
    "seed_interval",
    "summarize_outcomes",
    "wilson_interval",
    "win_rate",
    "winner",
]


# --------------------------------------------------------------------------- win rates


def wilson_interval(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion ``successes / n``.

    ``z = 1.96`` gives a 95% interval. With ``n == 0`` nothing is known and ``(0.0, 1.0)`` is
    returned. For win rates pass the number of *wins* (draws are not successes; see
    :func:`win_rate`).

    >>> [round(v, 4) for v in wilson_interval(8, 10)]
    [0.4902, 0.9433]
    """
    if n < 0 or successes < 0 or successes > n:
        raise ValueError(f"need 0 <= successes <= n, got successes={successes}, n={n}")
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    z2 = z * z
    denom = 1.0 + z2 / n
    centre = (p + z2 / (2.0 * n)) / denom
    half = z * math.sqrt(p * (1.0 - p) / n + z2 / (4.0 * n * n)) / denom
    # the interval always holds p; rounding alone put 1 - 1e-16 as the top of 6 wins in 6
    return max(0.0, min(p, centre - half)), min(1.0, max(p, centre + half))


# two-sided 95% Student t quantiles by degrees of freedom (seeds - 1)
_T95 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306, 9: 2.262}


def seed_interval(
    values: Sequence[float], low: float = -math.inf, high: float = math.inf
) -> dict[str, float | int | None]:
    """Mean over training seeds and its 95% Student t interval, clipped to ``[low, high]``.

    ``values`` holds one number per seed (a run's win rate, catch fraction, ...), so the
    interval says how far the mean would move with other seeds, which Wilson intervals over
    pooled rounds do not. With one seed there is no interval (``low``/``high`` are None);
    with three the t quantile is 4.3, so such intervals are wide. More than 10 seeds use
    the normal quantile 1.96.

    >>> r = seed_interval([0.57, 0.07, 0.23], low=0.0, high=1.0)
    >>> round(r["mean"], 3), round(r["low"], 3), round(r["high"], 3), r["seeds"]
    (0.29, 0.0, 0.924, 3)
    """
    vals = [float(v) for v in values]
    if not vals:
        raise ValueError("seed_interval needs at least one value")
    mean = statistics.fmean(vals)
    if len(vals) < 2:
        return {"mean": mean, "low": None, "high": None, "seeds": len(vals)}
    half = _T95.get(len(vals) - 1, 1.96) * statistics.stdev(vals) / math.sqrt(len(vals))
    return {
        "mean": mean,
        "low": max(low, mean - half),
        "high": min(high, mean + half),
        "seeds": len(vals),
    }


def win_rate(wins: int, n: int) -> float:
    """Plain win rate ``wins / n`` (draws count as non-wins); ``nan`` when ``n == 0``.

    Draws are *not* counted as half a win here, so the rate matches the Wilson interval on
    wins; report the draw count beside it (:func:`summarize_outcomes` does).
    """
    return float("nan") if n == 0 else wins / n


class OutcomeSummary(NamedTuple):
    """Counts of a series of rounds seen from one side, with its win rate and Wilson CI."""

    wins: int
    draws: int
    losses: int
    n: int
    win_rate: float
    low: float
    high: float


def summarize_outcomes(
    outcomes: Sequence[Outcome], side: Literal["a", "b"] = "a", z: float = 1.96
) -> OutcomeSummary:
    """Count wins/draws/losses of ``side`` over ``outcomes`` and attach the Wilson interval.

    >>> summarize_outcomes(["a", "a", "draw", "b"]).wins
    2
    """
    other = "b" if side == "a" else "a"
    wins = sum(1 for o in outcomes if o == side)
    draws = sum(1 for o in outcomes if o == "draw")
    losses = sum(1 for o in outcomes if o == other)
    n = len(outcomes)
    if wins + draws + losses != n:
        raise ValueError(f"unknown outcome in {set(outcomes)}; expected 'a', 'b' or 'draw'")
    low, high = wilson_interval(wins, n, z)
    return OutcomeSummary(wins, draws, losses, n, win_rate(wins, n), low, high)


# --------------------------------------------------------------------------- win rules


def _cmp(x: float, y: float) -> Outcome | None:
    if x > y:
        return "a"
    if y > x:
        return "b"
    return None


def battle_winner(survivors_a: int, survivors_b: int, reward_a: float, reward_b: float) -> Outcome:
    """Multibattle / Battle-Gathering rule: more survivors wins; a tie goes to the higher
    total team reward; equal survivors and equal reward is a draw.

    >>> battle_winner(3, 3, 10.0, 2.0)
    'a'
    """
    return _cmp(survivors_a, survivors_b) or _cmp(reward_a, reward_b) or "draw"


def predator_prey_winner(
    predators_alive: int,
    prey_alive: int,
    n_predators: int | None = None,
    n_prey: int | None = None,
    rule: PredatorPreyRule = "survivors",
) -> Outcome:
    """Predator-Prey rule; side ``"a"`` is the predators, ``"b"`` the prey.

    ``rule="survivors"`` (the reference code): compare the *counts* of surviving predators
    and surviving prey directly, equal counts is a draw. Prey have no attack, so predators
    do not die in the reference set-up: with the paper's 40 predators vs 20 prey the
    predators then win every round under this rule, whatever either side does.
    ``rule="fraction"``: compare surviving *fractions* ``alive / initial`` (needs
    ``n_predators`` and ``n_prey``), equal fractions is a draw; this removes the head-count
    advantage. The paper only states that equal survivors is a draw, so state the rule next
    to every predator-prey result.

    >>> predator_prey_winner(40, 20)
    'a'
    >>> predator_prey_winner(40, 20, n_predators=40, n_prey=20, rule="fraction")
    'draw'
    """
    if rule == "survivors":
        return _cmp(predators_alive, prey_alive) or "draw"
    if rule == "fraction":
        if not n_predators or not n_prey:
            raise ValueError("rule='fraction' needs positive n_predators and n_prey")
        # exact comparison of predators_alive / n_predators vs prey_alive / n_prey
        return _cmp(predators_alive * n_prey, prey_alive * n_predators) or "draw"
    raise ValueError(f"unknown predator-prey rule {rule!r}; use 'survivors' or 'fraction'")


def winner(
    task: str,
    survivors_a: int,
    survivors_b: int,
    reward_a: float = 0.0,
    reward_b: float = 0.0,
    n_a: int | None = None,
    n_b: int | None = None,
    rule: PredatorPreyRule = "survivors",
) -> Outcome:
    """Decide one round of ``task`` (``battle``, ``battle_gathering`` or ``predator_prey``).

    Battle tasks use :func:`battle_winner` (``rule`` ignored); ``predator_prey`` uses
    :func:`predator_prey_winner` with A = predators, B = prey, ``n_a``/``n_b`` the initial
    counts (needed for ``rule="fraction"``) and the rewards ignored.

    >>> winner("battle", 5, 5, 1.0, 1.0)
    'draw'
    """
    if task in BATTLE_TASKS:
        return battle_winner(survivors_a, survivors_b, reward_a, reward_b)
    if task in PREDATOR_PREY_TASKS:
        return predator_prey_winner(survivors_a, survivors_b, n_a, n_b, rule=rule)
    raise ValueError(f"unknown task {task!r}")


# --------------------------------------------------------------------------- paper ELO


def outcome_score(outcome: Outcome | float) -> float:
    """Score of side A: ``"a"`` -> 1, ``"draw"`` -> 0.5, ``"b"`` -> 0; numbers pass through."""
    if isinstance(outcome, str):
        try:
            return {"a": 1.0, "draw": 0.5, "b": 0.0}[outcome]
        except KeyError:
            raise ValueError(f"unknown outcome {outcome!r}") from None
    s = float(outcome)
    if s not in (0.0, 0.5, 1.0):
        raise ValueError(f"score must be 0, 0.5 or 1, got {s}")
    return s


def paper_elo(
    r1: float, r2: float, outcome: Outcome | float, k: float = 32.0
) -> tuple[float, float]:
    """The paper's Eq. 24-25 for one round, with the teams' *total rewards* as ratings.

    ``E1 = 1 / (1 + 10 ** ((R2 - R1) / 400))``, ``E2 = 1 - E1``,
    ``R1' = R1 + K (S1 - E1)``, ``R2' = R2 + K (S2 - E2)``, ``S1`` in {1, 0.5, 0} from
    ``outcome`` (``"a"``/``"draw"``/``"b"`` or the number), ``S2 = 1 - S1``.

    Reading (NOTES section 6): the paper substitutes the reward sums R1, R2 for ratings and
    averages R' over the rounds of a match, so its "ELO scores" are mean team rewards nudged
    by at most K. This is *not* a rating; it is reproduced so that the paper's tables can be
    compared. Use :func:`bradley_terry` for a real rating.

    >>> [round(v, 3) for v in paper_elo(100.0, 0.0, "a")]
    [111.518, -11.518]
    """
    s1 = outcome_score(outcome)
    e1 = 1.0 / (1.0 + 10.0 ** ((r2 - r1) / 400.0))
    e2 = 1.0 - e1
    return r1 + k * (s1 - e1), r2 + k * ((1.0 - s1) - e2)


def paper_elo_match(
    rewards_a: Sequence[float],
    rewards_b: Sequence[float],
    outcomes: Sequence[Outcome | float],
    k: float = 32.0,
) -> tuple[float, float]:
    """The paper's table value: :func:`paper_elo` per round, ``R'`` averaged over rounds.

    ``rewards_a[i]``, ``rewards_b[i]`` are the team total rewards of round ``i`` and
    ``outcomes[i]`` its result for side A. Returns ``(mean R1', mean R2')``.
    """
    if not (len(rewards_a) == len(rewards_b) == len(outcomes)):
        raise ValueError("rewards_a, rewards_b and outcomes must have the same length")
    if len(outcomes) == 0:
        raise ValueError("no rounds")
    pairs = np.array(
        [paper_elo(float(a), float(b), o, k) for a, b, o in zip(rewards_a, rewards_b, outcomes)]
    )
    return float(pairs[:, 0].mean()), float(pairs[:, 1].mean())


# --------------------------------------------------------------------------- ratings

Result = tuple[str, str, "Outcome | float"]
"""One round: ``(name_a, name_b, outcome for a)``."""


class RatingInterval(NamedTuple):
    """A rating with its bootstrap percentile interval."""

    rating: float
    low: float
    high: float


def bradley_terry(
    names: Sequence[str],
    results: Sequence[Result],
    prior: float = 0.1,
    mean: float = 1000.0,
    anchor: str | None = None,
    anchor_rating: float = 1000.0,
    max_iter: int = 100,
    tol: float = 1e-10,
) -> dict[str, float]:
    """Bradley-Terry ratings from round outcomes, on the Elo scale.

    Model: ``P(i beats j) = sigmoid(theta_i - theta_j)``; a draw counts as half a win for
    each side. ``theta`` maximises the log-likelihood minus ``prior / 2 * sum(theta ** 2)``
    (a Gaussian prior that keeps ratings finite when a player wins or loses every round),
    found by Newton's method (the objective is strictly concave). Ratings are
    ``ELO_SCALE * theta`` shifted so that their mean is ``mean``, or, with ``anchor``, so
    that ``anchor`` is at ``anchor_rating``. A 400-point gap means 10:1 odds.

    >>> r = bradley_terry(["x", "y"], [("x", "y", "a")] * 3 + [("x", "y", "b")])
    >>> r["x"] > r["y"]
    True
    """
    index = {name: i for i, name in enumerate(names)}
    if len(index) != len(names):
        raise ValueError("duplicate names")
    m = len(names)
    wins = np.zeros((m, m))  # wins[i, j]: score of i against j summed over rounds
    games = np.zeros((m, m))
    for a, b, o in results:
        i, j = index[a], index[b]
        if i == j:
            raise ValueError(f"a player cannot play itself: {a!r}")
        s = outcome_score(o)
        wins[i, j] += s
        wins[j, i] += 1.0 - s
        games[i, j] += 1.0
        games[j, i] += 1.0
    if prior <= 0 and m > 1:
        raise ValueError("prior must be > 0 to keep ratings finite")
    theta = np.zeros(m)
    score = wins.sum(axis=1)
    for _ in range(max_iter):
        p = 1.0 / (1.0 + np.exp(theta[None, :] - theta[:, None]))  # p[i, j] = P(i beats j)
        grad = score - (games * p).sum(axis=1) - prior * theta
        w = games * p * (1.0 - p)
        hess = w - np.diag(w.sum(axis=1)) - prior * np.eye(m)
        step = np.linalg.solve(hess, grad)
        theta = theta - step
        if np.max(np.abs(step)) < tol:
            break
    ratings = ELO_SCALE * theta
    if anchor is not None:
        ratings = ratings - ratings[index[anchor]] + anchor_rating
    else:
        ratings = ratings - ratings.mean() + mean
    return {name: float(ratings[i]) for name, i in index.items()}


def bootstrap_ratings(
    names: Sequence[str],
    results: Sequence[Result],
    n_boot: int = 200,
    seed: int = 0,
    level: float = 0.95,
    **bt_kwargs: float | str | None,
) -> dict[str, RatingInterval]:
    """:func:`bradley_terry` ratings with percentile bootstrap intervals.

    Each bootstrap replicate resamples the rounds (``results``) with replacement and refits;
    the interval is the ``(1 - level) / 2`` and ``(1 + level) / 2`` percentiles of each
    player's replicate ratings. ``bt_kwargs`` go to :func:`bradley_terry` (with the default
    mean centring, intervals describe the spread relative to the pool's mean).
    """
    point = bradley_terry(names, results, **bt_kwargs)  # type: ignore[arg-type]
    rng = np.random.default_rng(seed)
    n = len(results)
    samples = np.empty((n_boot, len(names)))
    for b in range(n_boot):
        idx = rng.integers(0, n, size=n) if n else np.zeros(0, dtype=int)
        r = bradley_terry(names, [results[i] for i in idx], **bt_kwargs)  # type: ignore[arg-type]
        samples[b] = [r[name] for name in names]
    lo_q, hi_q = 100.0 * (1.0 - level) / 2.0, 100.0 * (1.0 + level) / 2.0
    lows = np.percentile(samples, lo_q, axis=0)
    highs = np.percentile(samples, hi_q, axis=0)
    return {
        name: RatingInterval(point[name], float(lows[i]), float(highs[i]))
        for i, name in enumerate(names)
    }
