# POMFQ(FOR): mean action = mean of U samples of a per-agent Dirichlet over neighbour actions.
# Options: POMFQConfig in gamfq_trl/algorithms/pomfq.py.
defaults:
  - base_pomfq
  - _self_
