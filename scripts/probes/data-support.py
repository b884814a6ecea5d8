"""How far from the data the slider's closed loop goes, and what it does there (issue 38,
decision 0040).

Usage (from the repository root, with `paint_rs` installed, e.g. the venv `cargo test -p
paint-py` builds under the target folder, `paint-py-venv`):

    python scripts/probes/data-support.py CHECKPOINT PATIENT LAMBDA [K]

CHECKPOINT is a slider's tuned folder (`runs/<sweep>/trials/<id>-tuned`), PATIENT its
patient. A state's distance to the data is the Euclidean distance, in the checkpoint's
normalised features (the actor's input), to its K-th nearest (default 10) of 20,000 of the
dataset's states (a seeded draw). Calibrated on 5,000 other dataset states, it is measured
on the states of three 10-day closed-loop episodes under the slider at LAMBDA
(`paint_rs.T1DEnv`, `paper` preset, reset seeds 1000-1002, as `critic-disagreement.py`).
"Far" is beyond the 95th percentile of the dataset's own distances. Printed: the distances,
the share of far states, and the slider's mean departure from π_priori on near and far
states, per CGM band. A copy of the checkpoint under /tmp gets its safe range set to 5 so
that `paint_rs.Policy` serves it. About a minute."""
import sys

import numpy as np
import paint_rs
from probe_checkpoint import copy_checkpoint

src, patient, lam = sys.argv[1], sys.argv[2], float(sys.argv[3])
k = int(sys.argv[4]) if len(sys.argv) > 4 else 10
dst = '/tmp/probe-support-ckpt'
c = copy_checkpoint(src, dst, safe_lambda_max=5.0)
mean = np.array(c['normalization']['mean'], np.float32)
std = np.array(c['normalization']['std'], np.float32)
std = np.where(std > 0, std, 1)


def normalised(states):
    return ((states - mean) / std).astype(np.float32)


pol = paint_rs.Policy(dst, lambda_=lam)
prior = paint_rs.Policy(dst, lambda_=0.0)
data = paint_rs.load_dataset(c['training']['data'])
all_states = np.asarray(data['observations'])[:, :21]
draw = np.random.default_rng(0).permutation(len(all_states))
ref, held = all_states[draw[:20000]], all_states[draw[20000:25000]]
R = normalised(ref)
R2 = (R * R).sum(1)


def kth_distance(states):
    """Distance of each state to its k-th nearest reference state (chunks of 1,000)."""
    X = normalised(states)
    out = np.empty(len(X))
    for i in range(0, len(X), 1000):
        x = X[i:i + 1000]
        d2 = (x * x).sum(1)[:, None] + R2[None, :] - 2 * x @ R.T
        out[i:i + 1000] = np.sqrt(np.maximum(np.partition(d2, k - 1, axis=1)[:, k - 1], 0))
    return out


env = paint_rs.T1DEnv(patient=patient, preset='paper')
rows = []
for ep in range(3):
    obs, _ = env.reset(seed=1000 + ep)
    while True:
        a = float(np.asarray(pol(obs)).reshape(-1)[0])
        rows.append(np.asarray(obs, np.float64)[:21])
        obs, _, term, trunc, _ = env.step(np.array([a], dtype=np.float32))
        if term or trunc:
            break
loop = np.array(rows)
d_held = kth_distance(held)
far_at = np.percentile(d_held, 95)
print(f"{patient}, λ = {lam}: distance to the {k}-th nearest of 20,000 dataset states (normalised features); far: beyond {far_at:.3f}, the dataset's 95th percentile")
for name, X, d in (("dataset states (5,000 others)", held, d_held), (f"closed loop at λ = {lam}", loop, kth_distance(loop))):
    dep = np.asarray(pol(X)).reshape(-1) - np.asarray(prior(X)).reshape(-1)
    far = d > far_at
    print(f"  {name}: n {len(X)}, distance median {np.median(d):.3f} p90 {np.percentile(d, 90):.3f}; far {far.mean() * 100:.1f} %; "
          f"departure mean {dep.mean() * 1e3:+.2f}e-3 U/min (near {dep[~far].mean() * 1e3:+.2f}e-3, far {dep[far].mean() * 1e3 if far.any() else float('nan'):+.2f}e-3); "
          f"with no departure on far states {dep[~far].sum() / len(X) * 1e3:+.2f}e-3")
    for lo, hi in [(0, 100), (100, 140), (140, 180), (180, 250), (250, 1e9)]:
        m = (X[:, 0] >= lo) & (X[:, 0] < hi)
        if m.sum() < 20:
            continue
        n, f = m & ~far, m & far
        fmt = lambda sel: f"{dep[sel].mean() * 1e3:+6.2f}e-3" if sel.sum() else "   —    "
        print(f"    {lo:>3}-{hi if hi < 1e8 else '':<4} share {m.mean() * 100:5.1f} %, far {f.sum() / m.sum() * 100:5.1f} %; departure near {fmt(n)}, far {fmt(f)}; distance median {np.median(d[m]):.3f}")
