setting: any-n
algo: ppo
env:
  n_agents: 10
  topology: mixed
  max_cycles: 200
  obs_mode: sorted
  max_neighbors: 24
  history: 1
  reward: local
full_radius: true
num_swarms: 16
sizes:
- 6
- 10
- 16
- 24
- 32
vec_env: native
total_timesteps: 16000000
seed: 1
policy: MlpPolicy
hyperparams:
  n_steps: 32
  batch_size: 4096
  n_epochs: 5
  learning_rate: 0.0003
  gamma: 0.99
  gae_lambda: 0.95
  ent_coef: 0.0
  policy_kwargs:
    net_arch:
    - 64
    - 64
    features_extractor_class: NeighbourSet
    features_extractor_kwargs:
      hidden: 32
torch_threads: 1
log_every: 200000
checkpoint_every: 2000000
eval_every: 2000000
eval_runs: 200
eval_rounds: 0
eval_group: sparse
eval_seed: 72010001
tensorboard: false
wandb: false
