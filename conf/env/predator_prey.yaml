# Predator-Prey (NOTES §1): gamfq_trl.envs.make_env(**cfg) builds it.
task: predator_prey     # task name: battle | battle_gathering | predator_prey
map_size: 28            # side of the square map incl. the wall border (>= 12)
radius: null            # neighbour/observation radius R; null = task default (7 predators, 6 prey)
max_steps: 500          # episode truncation length
max_neighbors: 20       # K neighbour slots per agent
seed: null              # base seed (null = random)
num_envs: 1             # worlds stepped together (env batch size)
neighborhood: team      # neighbor_index over teammates ("team") or all groups ("all")
view_grid: ${algo.view_grid}  # also emit (g, "view") [B, n, C, H, W]; follows algo.view_grid
minimap: true           # MAgent2 minimap channels (whole-map density of each group) in the view grid: the MFQ authors' battle config has them; docs/learning.md
slot_order: column      # equal-distance order of the observation slots: column (by entity column; red sees teammates first, blue enemies first) | ego (each team from its own side); docs/learning.md
action_order: group    # order of the groups' actions into the engine, which decides contested moves: group (red first, MAgent2) | random (first group drawn each step); docs/learning.md
n_predator: 40          # predators (2x2)
n_prey: 20              # prey (1x1)
predator_size: 2        # predator body side
predator_hp: 10.0
predator_speed: 2.0
predator_view: 7.0      # MAgent2 view range (CircleRange)
predator_attack_range: 2.0
predator_damage: 2.0
predator_kill_reward: 5.0      # reward for killing a predator (prey cannot attack)
predator_attack_penalty: -0.3  # reward for any predator attack (attacking empty cells)
prey_hp: 2.0
prey_speed: 2.5
prey_view: 6.0
prey_kill_reward: 100.0        # paid to the predator that kills a prey
prey_dead_penalty: -0.5        # prey reward on dying
attack_prey_reward: 1.0        # predator hits prey: predator reward
attacked_prey_penalty: -1.0    # predator hits prey: prey reward
