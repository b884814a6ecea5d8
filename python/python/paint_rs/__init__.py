"""PAINT-rs from Python: the UVA/Padova simulator (simglucose 0.2.11's model, exact) as
gymnasium environments, PAINT datasets as numpy arrays, and trained policies.

    import gymnasium as gym
    import paint_rs  # registers the environments

    env = gym.make("paint/T1D-v0", patient="adult#003")
    envs = paint_rs.T1DVectorEnv(patients=["adult#003", "child#004"])
    data = paint_rs.load_dataset("runs/pipeline/data")
    policy = paint_rs.Policy("runs/pipeline/prior")  # doses = policy(data["observations"])
"""

import gymnasium as gym

from ._native import FEATURE_NAMES, N_FEATURES, Policy, generate_dataset
from .dataset import episodes, load_dataset, to_minari
from .envs import T1DEnv, T1DVectorEnv

__all__ = ["T1DEnv", "T1DVectorEnv", "Policy", "load_dataset", "episodes", "to_minari", "generate_dataset", "FEATURE_NAMES", "N_FEATURES"]

if "paint/T1D-v0" not in gym.registry:
    gym.register(
        id="paint/T1D-v0",
        entry_point="paint_rs.envs:T1DEnv",
        vector_entry_point="paint_rs.envs:T1DVectorEnv",
        disable_env_checker=False,
    )
