# SAC settings (off-policy, continuous "vector" directions), rl-zoo style: one key per setting.
# Off-policy updates cost more per agent step than PPO's: fewer swarms, more gradient steps.

sparse-n10:
  algo: sac
  num_swarms: 8
  total_timesteps: 1000000
  seed: 1
  full_radius: true
  env:
    n_agents: 10
    topology: sparse
    max_cycles: 200
    history: 1
    reward: local
  hyperparams:
    learning_rate: 3.0e-4
    buffer_size: 300000
    batch_size: 1024
    learning_starts: 10000
    train_freq: 1
    gradient_steps: 4
    gamma: 0.99
    policy_kwargs:
      net_arch: [64, 64]
      features_extractor_class: RangeChanges
  log_every: 50000
  checkpoint_every: 250000
  eval_every: 250000
  eval_runs: 200

tiny:
  algo: sac
  num_swarms: 2
  total_timesteps: 3000
  seed: 0
  env:
    n_agents: 10
    topology: sparse
    max_cycles: 50
    history: 1
  hyperparams:
    buffer_size: 10000
    batch_size: 64
    learning_starts: 500
    gradient_steps: 1
    policy_kwargs:
      net_arch: [32, 32]
  log_every: 1000
  checkpoint_every: 0
  eval_runs: 20
