# @package _global_
# The paper's settings (Table 1, NOTES §4): its 2000-episode schedule and the algorithm
# options the project's defaults changed (docs/learning.md); `python scripts/train.py train=paper`.
defaults:
  - base_train@train
  - _self_
train:
  episodes: 2000
  exploration_episodes: 300
  shared_network: false
  batch_size: 32
algo:
  hidden: 64
  lr_end: null
  recurrent: true
  view_grid: false
  lr: 1.0e-4
  target: boltzmann
  temperature_start: 1.0
  temperature_end: 0.05
