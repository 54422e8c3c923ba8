# POMFQ(FOR): mean action = mean of U samples of a per-agent Dirichlet over neighbour actions.
name: pomfq
hidden: 64
recurrent: true
lr: 1.0e-4
gamma: 0.95
tau: 0.005
loss_function: smooth_l1
target: boltzmann
temperature_start: 1.0
temperature_end: 0.01
epsilon_start: 0.0
epsilon_end: 0.0
reward_scale: 0.01
dirichlet_samples: 100   # U
dirichlet_prior: 1.0     # eta
