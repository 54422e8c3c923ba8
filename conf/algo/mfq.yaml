# MFQ with a fixed observation radius: mean action of every neighbour within R.
# Every option, its type and default: QAlgorithmConfig in gamfq_trl/algorithms/base.py.
defaults:
  - base_mfq
  - _self_
