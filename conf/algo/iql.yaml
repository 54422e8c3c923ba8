# Independent Q-learning: the same Q network and loss, no mean action.
# Options: QAlgorithmConfig in gamfq_trl/algorithms/base.py.
defaults:
  - base_iql
  - _self_
