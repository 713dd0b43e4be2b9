# PPO settings, rl-zoo style: one key per setting, the environment options beside the
# hyperparameters that train on them. Step counts are agent steps (slots x rounds).
# Train one with: swarm-env train --config training/configs/ppo.yaml --setting NAME --out DIR

# The shipped result (README, "Training"): N = 10 sparse swarms, 200 rounds, range-only.
sparse-n10:
  algo: ppo
  num_swarms: 64
  total_timesteps: 6000000
  seed: 1
  env:
    n_agents: 10
    topology: sparse
    max_cycles: 200
    obs_mode: sorted
    history: 2
    reward: diameter
  hyperparams:
    n_steps: 32
    batch_size: 4096
    n_epochs: 5
    learning_rate: 3.0e-4
    gamma: 0.99
    gae_lambda: 0.95
    ent_coef: 0.0
    policy_kwargs:
      net_arch: [64, 64]
  log_every: 100000
  checkpoint_every: 1000000
  eval_every: 1000000
  eval_runs: 200

# A tiny budget: the smoke test, the example, a quick look at the pipeline.
tiny:
  algo: ppo
  num_swarms: 8
  total_timesteps: 20000
  seed: 0
  env:
    n_agents: 10
    topology: sparse
    max_cycles: 50
    history: 1
  hyperparams:
    n_steps: 32
    batch_size: 512
    n_epochs: 2
    policy_kwargs:
      net_arch: [32, 32]
  log_every: 5000
  checkpoint_every: 10000
  eval_runs: 20
