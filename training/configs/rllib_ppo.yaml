# Ray RLlib PPO settings (new API stack: RLModule + Learner), one policy shared by every agent.
# Train one with:
#   swarm-env train --config training/configs/rllib_ppo.yaml --setting NAME --out DIR
# and join a running Ray cluster with --address HOST:PORT (docs/training-rllib.md). Needs the
# rllib extra. Fields (training/rllib/config.py, RllibConfig):
# - algo: rllib_ppo (what sends `swarm-env train` to RLlib instead of Stable-Baselines3)
# - iterations: algo.train() calls in all (--resume trains on to it); total_timesteps (agent
#   steps, 0: none) stops earlier when reached
# - num_env_runners: Ray actors stepping environments; num_envs_per_env_runner: swarms each
# - env: the options of swarm_env.parallel_env, as in the SB3 settings
# - hyperparams: keyword arguments of PPOConfig.training (train_batch_size_per_learner and
#   minibatch_size count env steps: one step of the whole swarm, n_agents agent steps)
# - model: RLlib's model_config of the default PPO RLModule (what the numpy export runs)
# - checkpoint_every: iterations between checkpoints/iter_K
# - eval_every (agent steps), eval_runs, eval_rounds, eval_group, eval_seed, tensorboard, wandb:
#   as in the SB3 configs (evaluations.csv, tensorboard/, wandb/)

# The SB3 sparse-n10 environment (N = 10 sparse swarms, 200 rounds, one round of memory, the
# local reward, full radius) with RLlib's PPO and a 64-64 tanh MLP on the raw observation.
sparse-n10:
  algo: rllib_ppo
  iterations: 400
  seed: 1
  full_radius: true
  num_env_runners: 2
  num_envs_per_env_runner: 4
  env:
    n_agents: 10
    topology: sparse
    max_cycles: 200
    obs_mode: sorted
    history: 1
    reward: local
  hyperparams:
    lr: 3.0e-4
    gamma: 0.99
    lambda_: 0.95
    train_batch_size_per_learner: 4000
    minibatch_size: 400
    num_epochs: 5
    entropy_coeff: 0.0
  model:
    fcnet_hiddens: [64, 64]
    fcnet_activation: tanh
  checkpoint_every: 25
  eval_runs: 200

# A tiny budget: the tests (tests/rllib), a quick look at the pipeline.
tiny:
  algo: rllib_ppo
  iterations: 2
  seed: 0
  full_radius: true
  num_env_runners: 2
  env:
    n_agents: 6
    topology: sparse
    max_cycles: 20
    history: 1
    reward: local
  hyperparams:
    train_batch_size_per_learner: 200
    minibatch_size: 100
    num_epochs: 1
  model:
    fcnet_hiddens: [16, 16]
  checkpoint_every: 1
  eval_runs: 10
