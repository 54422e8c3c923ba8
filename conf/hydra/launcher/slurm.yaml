# SLURM via submitit: `python scripts/train.py -m hydra/launcher=slurm env.radius=2,4,6,8`
defaults:
  - submitit_slurm
timeout_min: 180
cpus_per_task: 2
mem_gb: 16
nodes: 1
tasks_per_node: 1
partition: null
