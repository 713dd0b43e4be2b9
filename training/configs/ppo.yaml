# PPO settings, rl-zoo style: one key per setting, the environment options beside the
# hyperparameters that train on them. Step counts are agent steps (slots x rounds).
# Train one with: swarm-env train --config training/configs/ppo.yaml --setting NAME --out DIR

# The shipped result (docs/training-sb3.md, "The result"; training/models/sparse-n10): N = 10 sparse swarms,
# 200 rounds, range-only observations with one round of memory, the agent's own "local" reward,
# directions only (full radius), and the policy network fed range changes over the radius.
sparse-n10:
  algo: ppo
  num_swarms: 64
  total_timesteps: 16000000
  seed: 1
  full_radius: true
  env:
    n_agents: 10
    topology: sparse
    max_cycles: 200
    obs_mode: sorted
    history: 1
    reward: local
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
      features_extractor_class: RangeChanges
  log_every: 200000
  checkpoint_every: 2000000
  eval_every: 2000000
  eval_runs: 200

# The safe-RL comparison (docs/training-sb3.md, "Safe RL: what the shield buys";
# training/models/sparse-n10-unshielded): the sparse-n10 recipe, same hyperparameters, budget
# and seed, with the shield off. Two things change and one is added:
# - shield: false. A request of length l moves the agent l * max_step (max_step: 0.5 V, the
#   largest certified radius, that of an agent with no neighbour), with no cap: edges can break.
# - full_radius: false. With the shield, the full radius is always safe and fixing it removed
#   the short steps PPO otherwise settled on. Without it a full step is always 0.5 V, and an
#   agent with a neighbour beyond 0.5 V can only keep it by choosing a direction; the step
#   length is the policy's one other way to avoid breaking edges (a learned shield would
#   shrink its step as its farthest range nears V), so the policy picks it.
# - loss_penalty: 1.0 per edge lost, charged to both ends (the reward is local, per agent).
#   Magnitudes: the local reward is the change of the agent's mean range in V, so an episode's
#   return telescopes to (final - initial mean range), which lies in [-1, 1]; one round can add
#   at most max_step = 0.5; the shielded policy's episodes return about 0.2. At 1.0 a lost edge
#   costs at least as much as all the spread any episode can buy the agent, twice the most one
#   round can, about five times what the shielded policy earns: breaking an edge never pays.
# Measured (docs/training-sb3.md): degenerate. At 1.0 (the shipped model) and at 0.25 (--set
# env.loss_penalty=0.25) PPO learns to run: every agent requests the full step in a fixed
# direction from round 0, loses its edges in the first rounds and is then never charged again
# (episode return about -4.5 at 1.0, -1.7 at 0.25, where standing still returns 0); the swarm is
# disconnected in every evaluation run.
sparse-n10-unshielded:
  algo: ppo
  num_swarms: 64
  total_timesteps: 16000000
  seed: 1
  full_radius: false
  env:
    n_agents: 10
    topology: sparse
    max_cycles: 200
    obs_mode: sorted
    history: 1
    reward: local
    shield: false
    max_step: 0.5
    loss_penalty: 1.0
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
      features_extractor_class: RangeChanges
  log_every: 200000
  checkpoint_every: 2000000
  eval_every: 2000000
  eval_runs: 200

# A tiny budget: the smoke test, examples/train_tiny.py, a quick look at the pipeline. The
# recipe of sparse-n10 on 8 swarms and 50-round episodes.
tiny:
  algo: ppo
  num_swarms: 8
  total_timesteps: 20000
  seed: 0
  full_radius: true
  env:
    n_agents: 10
    topology: sparse
    max_cycles: 50
    history: 1
    reward: local
  hyperparams:
    n_steps: 32
    batch_size: 512
    n_epochs: 2
    policy_kwargs:
      net_arch: [32, 32]
      features_extractor_class: RangeChanges
  log_every: 5000
  checkpoint_every: 10000
  eval_runs: 20

# The any-size policy (README, "Training", "One policy for every swarm size";
# training/models/any-n): the NeighbourSet network of any-n-ppo below, taught by DAgger to
# do what the probe baseline does (training.sb3.imitation): four probes of 5% of the radius, then
# a full step away from the nearest neighbour's bearing estimated from them. history 4 holds a
# cycle of probes, and requests: scale-free gives each row its change over the probe's length
# times the probe's direction. The teacher drives the swarms for one episode (200 rounds) and
# labels every observation; then eight times the actor is fitted to all the labels so far and
# drives the swarms itself while the teacher labels what it sees. No PPO step follows
# (total_timesteps 0): PPO's exploration noise is far larger than a probe.
any-n:
  algo: ppo
  num_swarms: 16
  sizes: [6, 10, 16, 24, 32]
  total_timesteps: 0
  seed: 1
  full_radius: false
  eval_group: sparse
  env:
    n_agents: 10
    topology: mixed
    max_cycles: 200
    obs_mode: sorted
    max_neighbors: 24
    history: 4
    reward: local
  hyperparams:
    n_steps: 32
    batch_size: 4096
    policy_kwargs:
      net_arch: [64, 64]
      features_extractor_class: NeighbourSet
      features_extractor_kwargs: {hidden: 64, requests: scale-free}
  imitate: {teacher: "probe(away=2, crowd=3)", iterations: 8, rounds: 200, epochs: 4}
  eval_runs: 200

# The any-size policy trained by PPO alone (the shipped any-n before imitation; docs/any-size.md):
# the sparse-n10 recipe read as a set. NeighbourSet maps each visible
# neighbour's range and its change to 32 numbers with one shared network, mean- and max-pools
# them, and adds the agent's own inputs (none tied to the swarm's size), so the model runs at
# every n_agents. It trains on swarms of 6 to 32 agents at once (16 swarms of each size, one
# engine per size) from mixed starts; max_neighbors 24 is one slot count for all of them (the
# farthest 24 kept, the rest of a small swarm's slots padding). env.n_agents and eval_group
# set what the evaluations during training measure.
any-n-ppo:
  algo: ppo
  num_swarms: 16
  sizes: [6, 10, 16, 24, 32]
  total_timesteps: 16000000
  seed: 1
  full_radius: true
  eval_group: sparse
  env:
    n_agents: 10
    topology: mixed
    max_cycles: 200
    obs_mode: sorted
    max_neighbors: 24
    history: 1
    reward: local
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
      features_extractor_class: NeighbourSet
      features_extractor_kwargs: {hidden: 32}
  log_every: 200000
  checkpoint_every: 2000000
  eval_every: 2000000
  eval_runs: 200

# Reinforcement after imitation (docs/any-size.md, "Reinforcement after imitation"): PPO from
# the shipped any-n's DAgger weights (init), the any-n network and swarms, with what keeps
# PPO from unlearning the probes (training.sb3.guide): exploration noise of a few % of a step
# (log_std_init), a critic warm-up with the actor frozen, a slow actor, and a behaviour-cloning
# term to any-n's teacher (probe-crowd) that anneals to 0. The values were chosen by
# examples/tune_any_n_rl.py (Optuna, trial 0 of four) on its own validation seed, never the
# leaderboard's; the study: training/configs/any-n-rl-study.json.
any-n-rl:
  algo: ppo
  num_swarms: 16
  sizes: [6, 10, 16, 24, 32]
  total_timesteps: 1000000
  seed: 3
  full_radius: false
  eval_group: sparse
  init: any-n
  env:
    n_agents: 10
    topology: mixed
    max_cycles: 200
    obs_mode: sorted
    max_neighbors: 24
    history: 4
    reward: local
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
      features_extractor_class: NeighbourSet
      features_extractor_kwargs: {hidden: 64, requests: scale-free}
      log_std_init: -2.7
  guide: {teacher: "probe(away=2, crowd=3)", bc_coef: 1.0, bc_anneal: 1200000, actor_learning_rate: 3.8e-5, critic_warmup: 135168}
  log_every: 45056
  checkpoint_every: 225280
  eval_every: 450560
  eval_runs: 100
