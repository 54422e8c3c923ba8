# Training schedule (validated by the `base_train` schema in gamfq_trl/training/config.py).
defaults:
  - base_train
  - _self_
