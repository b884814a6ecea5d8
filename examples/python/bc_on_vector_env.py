"""A worked example of the Python door (issue 41): generate a PAINT dataset of the PID
demonstrator, load it as numpy arrays, fit the smallest offline policy there is (behaviour
cloning, a linear map from the 21 state features to the basal dose by least squares), and
judge it in closed loop on a 10-patient vector env against the scheduled basal.

    python examples/python/bc_on_vector_env.py [OUT_DIR]
"""
import sys
import tempfile
from pathlib import Path

import numpy as np

import paint_rs

PATIENTS = [f"adult#{i:03d}" for i in range(1, 11)]


def run(envs, policy, seed=0, days=3):
    """Mean CGM, TIR 70–180 and TBR < 70 (%) over `days` days of every env."""
    obs, _ = envs.reset(seed=seed)
    cgm = []
    for _ in range(days * 480):
        obs, _, _, _, info = envs.step(policy(obs))
        cgm.append(info["cgm_mg_dl"])
    cgm = np.array(cgm)
    return cgm.mean(), 100 * ((cgm >= 70) & (cgm <= 180)).mean(), 100 * (cgm < 70).mean()


def main():
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else Path(tempfile.mkdtemp()) / "data"
    paint_rs.generate_dataset(str(out), ["adult#003"], 20_000, seed=0)
    d = paint_rs.load_dataset(out)
    x = np.hstack([d["observations"].astype(np.float64), np.ones((len(d["actions"]), 1))])
    w, *_ = np.linalg.lstsq(x, d["actions"][:, 0].astype(np.float64), rcond=None)
    fitted = x @ w
    r2 = 1 - ((d["actions"][:, 0] - fitted) ** 2).mean() / d["actions"][:, 0].var()
    print(f"dataset: {len(fitted)} transitions of adult#003's PID demonstrator; linear behaviour cloning R² = {r2:.3f}")

    envs = paint_rs.T1DVectorEnv(patients=PATIENTS)
    high = envs.single_action_space.high[0]
    basal = np.array([paint_rs.T1DEnv(patient=p).basal_u_per_min for p in PATIENTS]).reshape(-1, 1)
    policies = {
        "scheduled basal": lambda obs: basal,
        "behaviour cloning": lambda obs: np.clip(np.hstack([obs, np.ones((len(obs), 1))]) @ w, 0, high).reshape(-1, 1),
    }
    print(f"closed loop on {len(PATIENTS)} adults, 3 days each (paper preset):")
    for name, policy in policies.items():
        mean, tir, tbr = run(envs, policy)
        print(f"  {name:18s} mean CGM {mean:6.1f} mg/dL, TIR {tir:5.1f} %, TBR {tbr:4.1f} %")


if __name__ == "__main__":
    main()
