"""TensorDictModules for mean-field MARL: encoder -> LSTM -> message -> GAT -> hard attention
-> mean-action aggregator -> Q head -> Boltzmann action selection.

Every module reads and writes keys under a group prefix (``group="red"`` gives
``("red", "observation")`` ...), laid out as in ``docs/data_layout.md``.
"""

from __future__ import annotations

from gamfq_trl.modules.actor import ActorHead
from gamfq_trl.modules.encoders import MessageEncoder, ObservationEncoder
from gamfq_trl.modules.exploration import BoltzmannActionSelector, boltzmann_probs
from gamfq_trl.modules.gat import GATScheduler
from gamfq_trl.modules.hard_attention import HardAttention
from gamfq_trl.modules.lstm import MultiAgentLSTM
from gamfq_trl.modules.mean_action import (
    DirichletMeanAction,
    MeanActionAggregator,
    RandomGate,
    masked_mean_action,
)
from gamfq_trl.modules.q_head import QHead

__all__ = [
    "ActorHead",
    "BoltzmannActionSelector",
    "DirichletMeanAction",
    "GATScheduler",
    "HardAttention",
    "MeanActionAggregator",
    "MessageEncoder",
    "MultiAgentLSTM",
    "ObservationEncoder",
    "QHead",
    "RandomGate",
    "boltzmann_probs",
    "masked_mean_action",
]
