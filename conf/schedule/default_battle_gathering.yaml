# Battle-Gathering's changes to train=default (composed after it, under `train`; the command
# line still wins: `env=battle_gathering train.episodes=400`). Its self-play runs beat
# `scripted` most at episodes 100-200 and lose it later (docs/learning.md "Battle-Gathering:
# a 150-episode schedule"); with the learning rate annealed over 150 episodes the final
# checkpoint is that network; a run takes 12-21 min beside another here (400 episodes: 33-96).
episodes: 150
