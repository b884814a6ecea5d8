"""Where the twin critics disagree, and what the slider does there (issue 38, decision 0040).

Usage (from the repository root, with `paint_rs` installed, e.g. the venv `cargo test -p
paint-py` builds under the target folder, `paint-py-venv`):

    python scripts/probes/critic-disagreement.py CHECKPOINT PATIENT LAMBDA

CHECKPOINT is a slider's tuned folder (`runs/<sweep>/trials/<id>-tuned`, critics in
`critic.safetensors` or the older `critic.bin`), PATIENT its patient. It compares 20,000 of
the dataset's states (seeded draw) with the states of three 10-day closed-loop episodes
under the slider at LAMBDA (`paint_rs.T1DEnv`, `paper` preset, reset seeds 1000-1002, as
`closed-loop-departure.py`): the critics' |Q1 - Q2| at the slider's own dose (the critics
read the normalised state, the normalised dose and λ/λ_max), per CGM band, on the states
where the slider cuts and where it adds, beside the mean departure from π_priori. A copy of
the checkpoint under /tmp gets its safe range set to 5 so that `paint_rs.Policy` serves it.
About a minute."""
import json, sys, struct
import numpy as np
import paint_rs
from probe_checkpoint import copy_checkpoint
src, patient, lam = sys.argv[1], sys.argv[2], float(sys.argv[3])
dst = '/tmp/probe-disagreement-ckpt'
c = copy_checkpoint(src, dst, safe_lambda_max=5.0)
def st(path):
    f = open(path, 'rb'); n = struct.unpack('<Q', f.read(8))[0]; h = json.loads(f.read(n)); base = 8 + n; raw = open(path, 'rb').read()
    return {k: np.frombuffer(raw[base + v['data_offsets'][0]: base + v['data_offsets'][1]], dtype='<f4').reshape(v['shape']) for k, v in h.items() if k != '__metadata__'}
import os
if os.path.exists(dst + '/critic.safetensors'):
    W = st(dst + '/critic.safetensors')
else:
    raw = np.fromfile(dst + '/critic.bin', dtype='<f4'); W = {}; k = 0
    for p in ('q1', 'q2'):
        for li, (i, o) in zip((0, 2, 4), ((23, 256), (256, 256), (256, 1))):
            W[f'{p}.{li}.weight'] = raw[k:k + i * o].reshape(i, o).T; k += i * o
            W[f'{p}.{li}.bias'] = raw[k:k + o]; k += o
    assert k == raw.size, (k, raw.size)
mean = np.array(c['normalization']['mean'], np.float32); std = np.array(c['normalization']['std'], np.float32); std = np.where(std > 0, std, 1)
amin, amax = c['action']['min_u_per_min'], c['action']['max_u_per_min']
def q(p, x):
    h = np.maximum(x @ W[p+'.0.weight'].T + W[p+'.0.bias'], 0); h = np.maximum(h @ W[p+'.2.weight'].T + W[p+'.2.bias'], 0)
    return (h @ W[p+'.4.weight'].T + W[p+'.4.bias'])[:, 0]
def qs(states, doses, lam):
    x = (states.astype(np.float32) - mean) / std
    a = (2 * (doses - amin) / (amax - amin) - 1).astype(np.float32)[:, None]
    l = np.full((len(x), 1), lam / c['slider']['lambda_max'], np.float32)
    z = np.hstack([x, a, l]); return q('q1', z), q('q2', z)
pol = paint_rs.Policy(dst, lambda_=lam); prior = paint_rs.Policy(dst, lambda_=0.0)
data = paint_rs.load_dataset(c['training']['data'])
S = np.asarray(data['observations'])[:, :21]
idx = np.random.default_rng(0).choice(len(S), 20000, replace=False); S = S[idx]
env = paint_rs.T1DEnv(patient=patient, preset='paper'); rows = []
for ep in range(3):
    obs, _ = env.reset(seed=1000 + ep)
    while True:
        a = float(np.asarray(pol(obs)).reshape(-1)[0]); rows.append(np.asarray(obs, np.float64)[:21])
        obs, r, term, trunc, _ = env.step(np.array([a], dtype=np.float32))
        if term or trunc: break
L = np.array(rows)
for name, X in (("dataset states", S), (f"closed loop at λ={lam}", L)):
    a = np.asarray(pol(X)).reshape(-1); p = np.asarray(prior(X)).reshape(-1); d = a - p
    q1, q2 = qs(X, a, lam); dis = np.abs(q1 - q2); spread = np.std(q1)
    print(f"{patient} {name}: n {len(X)}, |Q1-Q2| median {np.median(dis):.4f} p90 {np.percentile(dis,90):.4f} (Q1 spread {spread:.4f}); departure mean {d.mean()*1e3:+.2f}e-3")
    for lo, hi in [(0, 100), (100, 140), (140, 180), (180, 250), (250, 1e9)]:
        m = (X[:, 0] >= lo) & (X[:, 0] < hi)
        if m.sum() < 20: continue
        cut = m & (d < -1e-9); add = m & (d > 1e-9)
        print(f"   {lo:>3}-{hi if hi < 1e8 else '':<4} share {m.mean()*100:5.1f} %  |Q1-Q2| median {np.median(dis[m]):.4f}  on cuts {np.median(dis[cut]) if cut.sum() else float('nan'):.4f}  on adds {np.median(dis[add]) if add.sum() else float('nan'):.4f}  departure {d[m].mean()*1e3:+6.2f}e-3")
