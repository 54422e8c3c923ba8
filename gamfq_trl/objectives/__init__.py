"""Losses: mean-field DQN (GAMFQ, MFQ, POMFQ, IQL) and mean-field actor-critic (MFAC)."""

from __future__ import annotations

from gamfq_trl.objectives.mean_field_ac import MeanFieldActorCriticLoss
from gamfq_trl.objectives.mean_field_dqn import MeanFieldDQNLoss

__all__ = ["MeanFieldActorCriticLoss", "MeanFieldDQNLoss"]
