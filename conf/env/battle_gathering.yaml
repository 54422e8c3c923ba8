# Battle-Gathering (NOTES §1): Multibattle plus food: gamfq_trl.envs.make_env(**cfg) builds it.
task: battle_gathering          # task name: battle | battle_gathering | predator_prey
map_size: 28            # side of the square map incl. the wall border (>= 12)
radius: null            # neighbour/observation radius R (Manhattan < R); null = task default (6)
max_steps: 500          # episode truncation length
max_neighbors: 20       # K neighbour slots per agent
seed: null              # base seed (null = random); same seed + actions -> same rollout
num_envs: 1             # worlds stepped together (env batch size)
neighborhood: team      # neighbor_index over teammates ("team") or all groups ("all")
view_grid: ${algo.view_grid}  # also emit (g, "view") [B, n, C, H, W]; follows algo.view_grid
minimap: true           # MAgent2 minimap channels (whole-map density of each group) in the view grid: the MFQ authors' battle config has them; docs/learning.md
slot_order: column      # equal-distance order of the observation slots: column (by entity column; red sees teammates first, blue enemies first) | ego (each team from its own side); docs/learning.md
action_order: group    # order of the groups' actions into the engine, which decides contested moves: group (red first, MAgent2) | random (first group drawn each step); docs/learning.md
n_red: 25               # red agents
n_blue: 25              # blue agents
agent_size: 1           # body side; the paper text says 2x2, the reference code (default) 1x1
kill_reward: 5.0        # reward for killing an enemy. Training default (MAgent2 battle's value, docs/learning.md); the paper pays 200
step_reward: -0.005     # reward every step
dead_penalty: -0.1      # reward on dying
attack_penalty: -0.1    # reward for any attack (attacking empty cells)
attack_opponent_reward: 0.5  # extra reward for attacking an enemy. Training default, as on battle (docs/learning.md "Battle-Gathering: five seeds at 0.5 and at 1.0"); MAgent2 and the paper pay 0.2
n_food: 223             # food cells (a plus sign short of the borders + scattered 2x2 squares)
food_hp: 25.0           # hit points of one food cell
food_kill_reward: 5.0   # reward for destroying a food cell. Training default: level with a kill (docs/learning.md "Battle-Gathering after the view-order fix"); the paper pays 80
attack_food_reward: 0.0 # reward for attacking food. Training default; the paper pays 0.5
