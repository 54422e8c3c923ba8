"""Evaluation: win rules, statistics and ratings, fixed opponents and result plots.

``stats`` and ``actions`` need only numpy; ``opponents`` (the random / chaser / scripted
ladder) and ``attacks`` (attack accuracy and reach use) need torch/tensordict and
``plots`` matplotlib, both imported here too; ``flee`` scores predator-prey's prey moves. ``runs`` (load a trained run), ``faceoff``
(rounds between two sides), ``roles`` (predator-prey face-offs by role), ``tournament``
(round-robin + ratings) and ``report`` (Markdown over a folder of runs) build on them; see
README "Evaluation".
"""

from __future__ import annotations

from .actions import (
    PREDATOR_ATTACKS,
    PREY_MOVES,
    SMALL_ATTACKS,
    SMALL_MOVES,
    ActionTable,
    action_table,
    attack_offsets,
    move_offsets,
)
from .attacks import AttackCounts, AttackSpec, attack_counts, attack_rates, attack_specs
from .faceoff import DEFAULT_PP_RULE, FaceoffResult, faceoff, load_faceoff_json
from .flee import (
    FleeCounts,
    count_moves,
    flee_counts,
    flee_rates,
    move_distances,
    move_value_gaps,
)
from .formation import spread_trace, team_spread
from .opponents import (
    OPPONENTS,
    TASK_GROUPS,
    ChaserPolicy,
    RandomPolicy,
    ScriptedPolicy,
    make_opponent,
)
from .plots import plot_faceoff_bars, plot_radius_ablation, plot_training_curves
from .roles import (
    fixed_role_rows,
    fixed_roles_markdown,
    role_matrix,
    role_records,
    role_table,
    roles_markdown,
)
from .runs import LoadedRun, RunError, find_run_dirs, load_run, save_policy
from .stats import (
    ELO_SCALE,
    Outcome,
    OutcomeSummary,
    PredatorPreyRule,
    RatingInterval,
    battle_winner,
    bootstrap_ratings,
    bradley_terry,
    outcome_score,
    paper_elo,
    paper_elo_match,
    predator_prey_winner,
    summarize_outcomes,
    wilson_interval,
    win_rate,
    winner,
)
from .tournament import Tournament, round_robin

__all__ = [
    "DEFAULT_PP_RULE",
    "FaceoffResult",
    "LoadedRun",
    "RunError",
    "Tournament",
    "faceoff",
    "find_run_dirs",
    "load_faceoff_json",
    "load_run",
    "round_robin",
    "save_policy",
    "spread_trace",
    "team_spread",
    "ELO_SCALE",
    "OPPONENTS",
    "PREDATOR_ATTACKS",
    "PREY_MOVES",
    "SMALL_ATTACKS",
    "SMALL_MOVES",
    "TASK_GROUPS",
    "ActionTable",
    "AttackCounts",
    "AttackSpec",
    "ChaserPolicy",
    "FleeCounts",
    "Outcome",
    "OutcomeSummary",
    "PredatorPreyRule",
    "RandomPolicy",
    "RatingInterval",
    "ScriptedPolicy",
    "action_table",
    "attack_counts",
    "attack_offsets",
    "attack_rates",
    "attack_specs",
    "battle_winner",
    "bootstrap_ratings",
    "bradley_terry",
    "count_moves",
    "flee_counts",
    "flee_rates",
    "make_opponent",
    "move_distances",
    "move_offsets",
    "move_value_gaps",
    "outcome_score",
    "paper_elo",
    "paper_elo_match",
    "plot_faceoff_bars",
    "plot_radius_ablation",
    "plot_training_curves",
    "predator_prey_winner",
    "fixed_role_rows",
    "fixed_roles_markdown",
    "role_matrix",
    "role_records",
    "role_table",
    "roles_markdown",
    "summarize_outcomes",
    "wilson_interval",
    "win_rate",
    "winner",
]
