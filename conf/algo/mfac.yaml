# MFAC: mean-field actor-critic, mean action of all neighbours within R, trained on-policy.
name: mfac
hidden: 64
recurrent: true
view_grid: false        # also encode the view grid with a small conv net (needs env.view_grid=true)
view_encoder: mlp      # view grid encoder: mlp (flattened grid) | conv (two stride-2 convs)
lr: 1.0e-4
gamma: 0.95
tau: 0.005
loss_function: smooth_l1
reward_scale: 0.01
actor_temperature: 0.1   # softmax temperature of the actor
value_coef: 0.1
entropy_coef: 0.08
