"""Fast checks of gamfq_trl.evaluation.stats and .plots."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gamfq_trl.evaluation.plots import (
    plot_faceoff_bars,
    plot_radius_ablation,
    plot_training_curves,
)
from gamfq_trl.evaluation.stats import (
    battle_winner,
    bootstrap_ratings,
    bradley_terry,
    outcome_score,
    paper_elo,
    paper_elo_match,
    predator_prey_winner,
    seed_interval,
    summarize_outcomes,
    wilson_interval,
    win_rate,
    winner,
)

# ----------------------------------------------------------------------------- Wilson


def test_wilson_known_values() -> None:
    low, high = wilson_interval(8, 10)
    assert low == pytest.approx(0.4902, abs=1e-4)
    assert high == pytest.approx(0.9433, abs=1e-4)
    low, high = wilson_interval(0, 10)
    assert low == 0.0
    assert high == pytest.approx(0.2775, abs=1e-4)
    low, high = wilson_interval(10, 10)
    assert low == pytest.approx(0.7225, abs=1e-4)
    assert high == 1.0
    assert wilson_interval(0, 0) == (0.0, 1.0)
    with pytest.raises(ValueError):
        wilson_interval(3, 2)


@pytest.mark.parametrize("n", range(1, 41))
def test_wilson_interval_holds_the_rate_at_both_ends(n: int) -> None:
    # floating point once gave (0.61, 0.9999999999999999) for 6 of 6
    for k in (0, n):
        low, high = wilson_interval(k, n)
        assert low <= k / n <= high


def test_seed_interval_is_a_t_interval_over_seeds() -> None:
    # two seeds: t(1) = 12.706, sd = |a - b| / sqrt(2), half = 12.706 * sd / sqrt(2)
    r = seed_interval([0.2, 0.4])
    assert r["mean"] == pytest.approx(0.3) and r["seeds"] == 2
    assert r["high"] - r["mean"] == pytest.approx(12.706 * 0.1)
    # clipped to the value's range, and symmetric before clipping
    c = seed_interval([0.2, 0.4], low=0.0, high=1.0)
    assert (c["low"], c["high"]) == (0.0, 1.0)
    same = seed_interval([0.5, 0.5, 0.5])
    assert same["low"] == same["high"] == pytest.approx(0.5)
    # one seed: a mean and no interval; none: an error
    assert seed_interval([0.7]) == {"mean": 0.7, "low": None, "high": None, "seeds": 1}
    with pytest.raises(ValueError, match="at least one"):
        seed_interval([])
    # many seeds: the normal quantile
    many = seed_interval([0.0, 1.0] * 10)
    assert many["high"] - many["mean"] == pytest.approx(
        1.96 * np.std([0, 1] * 10, ddof=1) / math.sqrt(20)
    )


def test_win_rate_and_summary() -> None:
    assert win_rate(3, 4) == 0.75
    assert math.isnan(win_rate(0, 0))
    s = summarize_outcomes(["a", "a", "draw", "b", "a"])
    assert (s.wins, s.draws, s.losses, s.n) == (3, 1, 1, 5)
    assert s.win_rate == 0.6
    assert (s.low, s.high) == wilson_interval(3, 5)
    assert summarize_outcomes(["a", "b", "b"], side="b").wins == 2
    with pytest.raises(ValueError):
        summarize_outcomes(["x"])


# ----------------------------------------------------------------------------- winners


def test_battle_winner() -> None:
    assert battle_winner(5, 3, -10.0, 50.0) == "a"  # survivors first
    assert battle_winner(3, 5, 50.0, -10.0) == "b"
    assert battle_winner(4, 4, 2.0, 1.0) == "a"  # tie broken by reward
    assert battle_winner(4, 4, 1.0, 2.0) == "b"
    assert battle_winner(4, 4, 1.5, 1.5) == "draw"
    assert battle_winner(0, 0, 0.0, 0.0) == "draw"


def test_predator_prey_winner() -> None:
    assert predator_prey_winner(40, 20) == "a"
    assert predator_prey_winner(10, 20) == "b"
    assert predator_prey_winner(20, 20) == "draw"
    kw = {"n_predators": 40, "n_prey": 20, "rule": "fraction"}
    assert predator_prey_winner(40, 20, **kw) == "draw"  # 1.0 vs 1.0
    assert predator_prey_winner(40, 10, **kw) == "a"  # 1.0 vs 0.5
    assert predator_prey_winner(30, 20, **kw) == "b"  # 0.75 vs 1.0
    assert predator_prey_winner(20, 10, **kw) == "draw"  # 0.5 vs 0.5, exact
    assert predator_prey_winner(1, 1, n_predators=3, n_prey=3, rule="fraction") == "draw"
    with pytest.raises(ValueError):
        predator_prey_winner(1, 1, rule="fraction")
    with pytest.raises(ValueError):
        predator_prey_winner(1, 1, rule="nope")  # type: ignore[arg-type]


def test_winner_dispatch() -> None:
    assert winner("battle", 3, 3, 1.0, 0.0) == "a"
    assert winner("battle_gathering", 2, 3) == "b"
    assert winner("predator_prey", 40, 20, 0.0, 999.0) == "a"  # rewards ignored
    assert winner("predator_prey", 40, 20, n_a=40, n_b=20, rule="fraction") == "draw"
    with pytest.raises(ValueError):
        winner("chess", 1, 0)


# ----------------------------------------------------------------------------- paper ELO


def test_paper_elo_hand_computed() -> None:
    e1 = 1.0 / (1.0 + 10.0 ** (-100.0 / 400.0))  # 0.640065
    assert e1 == pytest.approx(0.640065, abs=1e-6)
    r1, r2 = paper_elo(100.0, 0.0, "a")
    assert r1 == pytest.approx(111.5179, abs=1e-3)
    assert r2 == pytest.approx(-11.5179, abs=1e-3)
    r1, r2 = paper_elo(100.0, 0.0, "b")
    assert r1 == pytest.approx(79.5179, abs=1e-3)
    assert r2 == pytest.approx(20.4821, abs=1e-3)
    r1, r2 = paper_elo(100.0, 0.0, "draw")
    assert r1 == pytest.approx(100.0 + 32 * (0.5 - e1))
    assert paper_elo(0.0, 0.0, 1.0) == (16.0, -16.0)
    assert paper_elo(0.0, 0.0, 1.0, k=10) == (5.0, -5.0)
    assert outcome_score("draw") == 0.5
    with pytest.raises(ValueError):
        outcome_score(0.3)


def test_paper_elo_match_averages_rounds() -> None:
    ra, rb, out = [100.0, 0.0], [0.0, 0.0], ["a", "b"]
    m1, m2 = paper_elo_match(ra, rb, out)
    assert m1 == pytest.approx((111.5179 + (0.0 - 16.0)) / 2, abs=1e-3)
    assert m2 == pytest.approx((-11.5179 + 16.0) / 2, abs=1e-3)
    with pytest.raises(ValueError):
        paper_elo_match([1.0], [], ["a"])


# ----------------------------------------------------------------------------- ratings


def _synthetic_results(
    strengths: dict[str, float], rounds: int, seed: int
) -> list[tuple[str, str, str]]:
    rng = np.random.default_rng(seed)
    names = list(strengths)
    out = []
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            p = 1.0 / (1.0 + 10 ** ((strengths[b] - strengths[a]) / 400.0))
            for _ in range(rounds):
                u = rng.random()
                out.append((a, b, "a" if u < p * 0.9 else ("draw" if u < p * 0.9 + 0.1 else "b")))
    return out


def test_bradley_terry_recovers_order() -> None:
    strengths = {"w": 0.0, "x": 150.0, "y": 300.0, "z": 600.0}
    results = _synthetic_results(strengths, rounds=200, seed=1)
    r = bradley_terry(list(strengths), results)
    assert sorted(r, key=r.get) == ["w", "x", "y", "z"]
    assert np.mean(list(r.values())) == pytest.approx(1000.0)
    anchored = bradley_terry(list(strengths), results, anchor="w", anchor_rating=0.0)
    assert anchored["w"] == pytest.approx(0.0)
    assert anchored["z"] == pytest.approx(r["z"] - r["w"])
    assert 400 < anchored["z"] < 800  # roughly the true 600-point gap


def test_bradley_terry_stays_finite() -> None:
    r = bradley_terry(["a", "b"], [("a", "b", "a")] * 20)
    assert all(math.isfinite(v) for v in r.values())
    assert r["a"] > r["b"]
    r = bradley_terry(["a", "b"], [("a", "b", "draw")] * 5)
    assert r["a"] == pytest.approx(r["b"])
    r = bradley_terry(["a", "b", "c"], [("a", "b", 1.0)])  # c never played
    assert r["c"] == pytest.approx(1000.0, abs=1e-6)  # prior mean, by symmetry


def test_bootstrap_intervals_contain_estimate() -> None:
    strengths = {"p": 0.0, "q": 200.0, "r": 400.0}
    results = _synthetic_results(strengths, rounds=60, seed=2)
    ci = bootstrap_ratings(list(strengths), results, n_boot=100, seed=0)
    for iv in ci.values():
        assert iv.low <= iv.rating <= iv.high
        assert iv.high > iv.low
    again = bootstrap_ratings(list(strengths), results, n_boot=100, seed=0)
    assert again == ci  # deterministic given the seed
    assert ci["r"].low > ci["p"].high  # a 400-point gap is resolved by 120 rounds each


# ----------------------------------------------------------------------------- plots


def test_plots_write_png(tmp_path) -> None:
    rng = np.random.default_rng(0)
    ep = np.arange(50)
    curves = {
        "gamfq": (ep, 0.5 * ep + rng.normal(0, 3, 50)),
        "mfq": (ep, 0.2 * ep + rng.normal(0, 3, 50)),
    }
    paths = [
        plot_training_curves(curves, tmp_path / "curves.png"),
        plot_faceoff_bars(
            [
                {"label": "gamfq vs mfq", "wins": 7, "n": 10, "draws": 1},
                {"label": "gamfq vs random", "wins": 10, "n": 10},
            ],
            tmp_path / "sub" / "bars.png",
        ),
        plot_radius_ablation(
            [
                {"label": "gamfq", "radius": 4, "mean": 0.5, "low": 0.3, "high": 0.7},
                {"label": "gamfq", "radius": 6, "mean": 0.7, "low": 0.5, "high": 0.85},
                {"label": "mfq", "radius": 4, "mean": 0.4, "err": 0.1},
                {"label": "mfq", "radius": 6, "mean": 0.45, "err": 0.1},
            ],
            tmp_path / "radius.png",
            metric="win rate",
        ),
    ]
    for p in paths:
        assert p.exists()
        data = p.read_bytes()
        assert len(data) > 1000
        assert data[:8] == b"\x89PNG\r\n\x1a\n"
