# SwarmEnvTask.MIXED_N16 (examples/benchmarl_recipe.py): options of swarm_env.parallel_env, as
# in training/configs/ppo.yaml's settings (200 rounds, one round of memory, the local reward),
# and full_radius (not an env option: SwarmBatchEnv scales each action to unit length).
n_agents: 16
topology: mixed
max_cycles: 200
obs_mode: sorted
history: 1
reward: local
full_radius: true
