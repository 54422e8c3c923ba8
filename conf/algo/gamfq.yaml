# GAMFQ (paper): learned GAT + Gumbel hard attention picks whose mean action counts.
# Every option, its type and default: GAMFQConfig in gamfq_trl/algorithms/gamfq.py.
defaults:
  - base_gamfq
  - _self_
