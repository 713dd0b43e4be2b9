"""Learning on the swarm: the Stable-Baselines3 and Ray RLlib pipelines and the policies they make.

- ``training.policy``: what a trained policy is, mostly without torch: a saved model's zip and
  options (``model_file``), its ``policy.pth`` (``state_dict``) and its actor (``actor``) read
  without unpickling anything, member sizes bounded (what ``ModelPolicy.load`` uses);
  ``ModelPolicy`` (``model_policy``), a saved model as a ``baselines.policies.Policy``
  (``swarm-env evaluate --policy DIR/model.zip``); a trained actor as plain arrays
  (``numpy_policy``, ``policy_numpy.npz``, what an RLlib run exports); the per-user HMAC
  signatures of checkpoints that ``--resume`` checks (``signing``: resuming unpickles, a
  checkpoint is code as much as data).
- ``training.sb3``: the Stable-Baselines3 pipeline: ``TrainConfig`` (``config``), the rules its
  values are checked by (``rules``, the RLlib config's too), its YAML files and ``--set``
  overrides (``config_file``, read by ``yaml_loader``), the memory a run needs (``sizing``),
  ``train(config, out)`` (``train``, what ``swarm-env train`` runs) with its vector env
  (``envs``), its checkpoints (``checkpoints``) and its callback (``monitor``), the CSVs and the
  evaluator (``run_logs``) and the trackers (``tracking``) that both backends write, figures,
  DAgger (``imitation``) and the generic SuperSuit path.
- ``training.rllib``: the Ray RLlib backend of ``swarm-env train`` (``algo: rllib_ppo``; the
  ``rllib`` extra), PPO with one module shared by all agents: ``config``, ``algorithm`` (the
  env, the PPO config, the numpy export), ``checkpoints`` (signed, copied for a resume), ``train``.
- At the top: ``commands`` (``swarm-env train``), ``bench`` (``swarm-env bench --training``),
  ``shipped`` (the shipped models and configs, package data), ``inputs`` (what the networks
  read, in numpy) and ``features`` (the SB3 features extractors, in torch; saved model zips name
  them by that path, ``training.features.NeighbourSet``).

Needs the ``train`` extra (``pip install -c constraints.txt -e ".[train]"``). Dependencies point
one way: ``training`` -> ``baselines`` -> ``swarm_env``.
"""
