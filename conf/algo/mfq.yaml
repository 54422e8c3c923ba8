# MFQ with a fixed observation radius: mean action of every neighbour within R.
name: mfq
hidden: 64
recurrent: true
view_grid: false        # also encode the view grid with a small conv net (needs env.view_grid=true)
view_encoder: mlp      # view grid encoder: mlp (flattened grid) | conv (two stride-2 convs)
lr: 1.0e-4
gamma: 0.95
tau: 0.005
loss_function: smooth_l1
target: boltzmann
temperature_start: 1.0   # Boltzmann temperature (relative to the std of Q) decays ...
temperature_end: 0.05    # ... to this over train.exploration_episodes
epsilon_start: 1.0       # epsilon-uniform mixing: starts fully random ...
epsilon_end: 0.05        # ... and decays with the same schedule
reward_scale: 0.01
