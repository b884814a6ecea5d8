"""Steps per second through gymnasium's API (issue 41, item 4): PAINT-rs's T1DEnv (one
env) and T1DVectorEnv (30 patients), or simglucose 0.2.11's own gymnasium env
(T1DSimGymnaisumEnv), with a constant basal action. Prints one JSON line.

Usage: python gym_speed.py paint-env|paint-vector|simglucose STEPS
(benches/gym_speed.sh runs all three, each in its own virtualenv, and prints the ratios).
"""
import json
import sys
import time

import numpy as np

ALL30 = [f"adolescent#{i:03d}" for i in range(1, 11)] + [f"adult#{i:03d}" for i in range(1, 11)] + [
    f"child#{i:03d}" for i in range(1, 11)]

what, steps = sys.argv[1], int(sys.argv[2])


def single(name, env):
    """`steps` steps of one env at a constant 0.01 U/min, resetting where an episode ends."""
    env.reset(seed=0)
    a = np.array([0.01], dtype=np.float32)
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    dt = time.perf_counter() - t0
    print(json.dumps({"env": name, "envs": 1, "steps": steps, "s": dt, "patient_steps_per_s": steps / dt}))


if what == "paint-env":
    from paint_rs import T1DEnv

    single("paint_rs.T1DEnv", T1DEnv(patient="adult#003", observation="cgm", reward="risk_diff"))
elif what == "paint-vector":
    from paint_rs import T1DVectorEnv

    envs = T1DVectorEnv(patients=ALL30, observation="cgm", reward="risk_diff")
    envs.reset(seed=0)
    a = np.full((30, 1), 0.01, dtype=np.float32)
    t0 = time.perf_counter()
    for _ in range(steps):
        envs.step(a)
    dt = time.perf_counter() - t0
    print(json.dumps({"env": "paint_rs.T1DVectorEnv", "envs": 30, "steps": steps, "s": dt,
                      "patient_steps_per_s": 30 * steps / dt}))
elif what == "simglucose":
    from simglucose.envs import T1DSimGymnaisumEnv

    single("simglucose 0.2.11 T1DSimGymnaisumEnv", T1DSimGymnaisumEnv(patient_name="adult#003"))
else:
    sys.exit(f"unknown '{what}': paint-env, paint-vector or simglucose")
