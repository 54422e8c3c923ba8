# The paper's schedule (Table 1, NOTES §4): 2000 episodes, lr 1e-4 is in algo/.
defaults:
  - base_train
  - _self_
episodes: 2000
exploration_episodes: 300
