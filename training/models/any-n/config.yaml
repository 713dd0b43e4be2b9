setting: any-n
algo: ppo
env:
  n_agents: 10
  topology: mixed
  max_cycles: 200
  obs_mode: sorted
  max_neighbors: 24
  history: 4
  reward: local
full_radius: false
num_swarms: 16
sizes:
- 6
- 10
- 16
- 24
- 32
vec_env: native
total_timesteps: 0
seed: 1
policy: MlpPolicy
hyperparams:
  n_steps: 32
  batch_size: 4096
  policy_kwargs:
    net_arch:
    - 64
    - 64
    features_extractor_class: NeighbourSet
    features_extractor_kwargs:
      hidden: 64
      requests: scale-free
torch_threads: 1
log_every: 50000
checkpoint_every: 500000
eval_every: 0
eval_runs: 200
eval_rounds: 0
eval_group: sparse
eval_seed: 72010001
init: ''
imitate:
  teacher: probe(away=2, crowd=3)
  iterations: 8
  rounds: 200
  epochs: 4
  learning_rate: 0.001
  batch_size: 4096
guide: {}
tensorboard: false
wandb: false
