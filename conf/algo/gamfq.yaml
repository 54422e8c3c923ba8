# GAMFQ (paper): learned GAT + Gumbel hard attention picks whose mean action counts.
name: gamfq
hidden: 64
recurrent: true
view_grid: false        # also encode the view grid with a small conv net (needs env.view_grid=true)
lr: 1.0e-4
gamma: 0.95
tau: 0.005
loss_function: smooth_l1
target: boltzmann        # boltzmann (Eq. 17) | double | max
temperature_start: 1.0   # Boltzmann temperature (relative to the std of Q) decays ...
temperature_end: 0.05    # ... to this over train.exploration_episodes
epsilon_start: 1.0       # epsilon-uniform mixing: starts fully random ...
epsilon_end: 0.05        # ... and decays with the same schedule
reward_scale: 0.01
gat_hidden: 64
gat_heads: 4
gumbel_tau: 1.0
gate: score_budget       # how the hard attention is trained: paper (straight-through Gumbel on the
                         # GAT features, drifts to keep-all) | straight_through | budget | score |
                         # score_budget (REINFORCE on the TD error + KL budget); README "GAMFQ's gate"
gate_budget: 0.1         # the budget's keep probability p in KL(Bernoulli(pi) || Bernoulli(p))
gate_budget_coef: 0.1    # weight of the budget term (loss_gate_prior)
gate_score_coef: 1.0     # weight of the REINFORCE term (loss_gate_score)
