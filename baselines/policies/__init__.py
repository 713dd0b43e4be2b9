"""The reference policies: one module per family, their registry and loader, the rollout."""

from baselines.policies.base import (
    Policy,
    frame_radius,
    mean_visible_range,
    nearest_range,
    nearest_visible_range,
)
from baselines.policies.blind import Alpha, Ballistic, RandomDirection, Stay
from baselines.policies.centroid import Centroid
from baselines.policies.probe import Probe, ProbeCrowd, probe_axes
from baselines.policies.registry import (
    POLICIES,
    UnknownPolicyFormat,
    load_policy,
    make_policy,
    model_folders,
    names_a_baseline,
    names_a_path,
    policy_spec,
    register_policy,
    shipped_models,
)
from baselines.policies.rollout import act_in_env, run_env_episode
from baselines.policies.tumble import Tumble

__all__ = [
    "POLICIES",
    "Alpha",
    "Ballistic",
    "Centroid",
    "Policy",
    "Probe",
    "ProbeCrowd",
    "RandomDirection",
    "Stay",
    "Tumble",
    "UnknownPolicyFormat",
    "act_in_env",
    "frame_radius",
    "load_policy",
    "make_policy",
    "mean_visible_range",
    "model_folders",
    "names_a_baseline",
    "names_a_path",
    "policy_spec",
    "nearest_range",
    "nearest_visible_range",
    "probe_axes",
    "register_policy",
    "run_env_episode",
    "shipped_models",
]
