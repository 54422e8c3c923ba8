# Top-level config: `python scripts/train.py algo=gamfq env=predator_prey train.episodes=200`
defaults:
  - env: battle
  - algo: gamfq
  - logger: wandb
  - _self_          # before train: a train preset (train=paper) may override algo options
  - train: default
  # a task's own changes to train=default's schedule (conf/schedule/default_<task>.yaml, if any;
  # none for train=paper): Battle-Gathering trains 150 episodes (docs/learning.md)
  - optional schedule@train: ${train}_${env}

# the training default adds the view grid to every algorithm's input (docs/learning.md: it is
# what lets a team aim its attacks); algo.view_grid=false goes back to the feature vector
algo:
  view_grid: true
  # a wider network with a learning rate that decays over the run: together they held the
  # gains of self-play (docs/learning.md "A wider network"); train=paper restores 64 / constant
  hidden: 128
  lr_end: 5.0e-5

seed: 0          # seeds python, numpy, torch and the worlds (CPU runs are repeatable)
device: cpu      # cpu | cuda | cuda:N (networks, replay buffer and losses)

hydra:
  run:
    dir: runs/${env.task}/${algo.name}/seed${seed}_${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}_${algo.name}_${env.task}_seed${seed}
  job:
    chdir: false
