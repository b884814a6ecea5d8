"""How a slider's failed episodes end (issue 38, docs/decisions/0044-the-high-guard.md).

Usage (from the repository root, with the `paint_rs` package installed in the Python that
runs it, e.g. the venv `cargo test -p paint-py` builds under the target folder, `paint-py-venv`):

    [EVAL_SEED=S] python scripts/probes/runaway-trace.py CHECKPOINT PATIENT LAMBDAS

For each λ it runs five 10-day episodes of the `paper` preset (`paint_rs.T1DEnv`, reset
seeds 1000-1004; with EVAL_SEED, episodes 0-4 of that evaluation seed, the very episodes
`trainer lambda-curve` scores on it, e.g. 104372000260096 for training seed 0) under the
slider at λ, beside π_priori's dose on the same states, and
prints per episode whether it failed, its lowest and highest BG and mean doses; for a
failed one the hours it spent above 400 mg/dL before the end, the slider's and π_priori's
doses there, and the share of time and doses per CGM band. A copy of the checkpoint under
/tmp gets its safe range set to the largest λ asked, so that `paint_rs.Policy` serves it;
the original is not touched. Seconds per λ."""
import os, sys
import numpy as np
import paint_rs
from probe_checkpoint import copy_checkpoint

src, patient = sys.argv[1], sys.argv[2]
lams = [float(x) for x in sys.argv[3].split(',')]
dst = '/tmp/probe-runaway-' + patient.replace('#', '_')
copy_checkpoint(src, dst, safe_lambda_max=max(lams))  # served for this probe only (a copy)
prior = paint_rs.Policy(dst, lambda_=0.0)
bands = [(0, 180), (180, 300), (300, 400), (400, 2000)]
for lam in lams:
    pol = paint_rs.Policy(dst, lambda_=lam)
    env = paint_rs.T1DEnv(patient=patient, preset='paper')
    basal = env.basal_u_per_min
    for ep in range(5):
        eval_seed = os.environ.get("EVAL_SEED")
        obs, _ = env.reset(seed=1000 + ep) if eval_seed is None else env.reset(seed=int(eval_seed), options={"episode": ep})
        rows = []
        while True:
            a = float(np.asarray(pol(obs)).reshape(-1)[0])
            p = float(np.asarray(prior(obs)).reshape(-1)[0])
            nxt, _, term, trunc, info = env.step(np.array([a], dtype=np.float32))
            rows.append((obs[0], info['bg_mg_dl'], a, p))
            obs = nxt
            if term or trunc:
                break
        cgm, bg, a, p = np.array(rows).T
        n = len(cgm)
        line = (f"λ={lam} episode {ep}: {n} steps, {'FAILED' if term else 'ok'}, mean CGM {cgm.mean():.0f}, "
                f"BG {bg.min():.0f}-{bg.max():.0f} mg/dL, dose {a.mean() * 1e3:.2f}e-3, π_priori {p.mean() * 1e3:.2f}e-3, "
                f"basal {basal * 1e3:.2f}e-3 U/min")
        if term:
            high = np.where(bg > 400)[0]
            k = high[0] if len(high) else n - 1
            line += (f"\n   ends at BG {bg[-1]:.0f}; above 400 mg/dL for the last {(n - k) * 3 / 60:.1f} h: dose "
                     f"{a[k:].mean() * 1e3:.2f}e-3 (zero on {np.mean(a[k:] < 1e-6) * 100:.0f} %), π_priori {p[k:].mean() * 1e3:.2f}e-3")
            for lo, hi in bands:
                m = (cgm >= lo) & (cgm < hi)
                if m.any():
                    line += f"\n   CGM {lo}-{hi}: {m.mean() * 100:.1f} % of steps, dose {a[m].mean() * 1e3:.2f}e-3, π_priori {p[m].mean() * 1e3:.2f}e-3"
        print(line, flush=True)
