# GAMFQ (paper): learned GAT + Gumbel hard attention picks whose mean action counts.
name: gamfq
hidden: 64
recurrent: true
lr: 1.0e-4
gamma: 0.95
tau: 0.005
loss_function: smooth_l1
target: boltzmann        # boltzmann (Eq. 17) | double | max
temperature_start: 1.0   # Boltzmann exploration decays linearly ...
temperature_end: 0.01    # ... to this over train.exploration_episodes
epsilon_start: 0.0
epsilon_end: 0.0
reward_scale: 0.01
gat_hidden: 64
gat_heads: 4
gumbel_tau: 1.0
