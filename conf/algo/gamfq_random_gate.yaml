# Ablation: GAMFQ with the hard attention replaced by a Bernoulli(keep_probability) gate
# (what the authors' code ran). Options: RandomGateConfig in gamfq_trl/algorithms/gamfq_random_gate.py.
defaults:
  - base_gamfq_random_gate
  - _self_
