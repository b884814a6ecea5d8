"""Where in closed loop a slider adds and cuts insulin (issue 38, docs/decisions/0040-the-guard-on-a-fall.md).

Usage (from the repository root, with the `paint_rs` package installed in the Python that
runs it, e.g. the venv `cargo test -p paint-py` builds under the target folder, `paint-py-venv`):

    python scripts/probes/closed-loop-departure.py CHECKPOINT PATIENT LAMBDAS

CHECKPOINT is a slider's tuned folder (a sweep's `runs/<sweep>/trials/<id>-tuned`), PATIENT
its patient, LAMBDAS comma-separated. For each λ it runs three 10-day episodes of the
`paper` preset (`paint_rs.T1DEnv`, reset seeds 1000-1002) under the slider at λ and prints,
per CGM band and trend (falling: the reading below the mean of its last 30-minute window),
the share of time, the mean departure from π_priori's dose on the same states (U/min) and
how often it adds or cuts. A copy of the checkpoint under /tmp gets its safe range set to
the largest λ asked, so that `paint_rs.Policy` serves it; the original is not touched.
Seconds per λ."""
import sys
import numpy as np
import paint_rs
from probe_checkpoint import copy_checkpoint

src, patient = sys.argv[1], sys.argv[2]
lams = [float(x) for x in sys.argv[3].split(',')]
dst = '/tmp/probe-ckpt-' + patient.replace('#', '_')
copy_checkpoint(src, dst, safe_lambda_max=max(lams))  # served for this probe only (a copy)
prior = paint_rs.Policy(dst, lambda_=0.0)
bands = [(0, 100), (100, 140), (140, 180), (180, 250), (250, 1e9)]
for lam in lams:
    pol = paint_rs.Policy(dst, lambda_=lam)
    env = paint_rs.T1DEnv(patient=patient, preset='paper')
    rows = []
    for ep in range(3):
        obs, _ = env.reset(seed=1000 + ep)
        while True:
            a = float(np.asarray(pol(obs)).reshape(-1)[0]); p = float(np.asarray(prior(obs)).reshape(-1)[0])
            rows.append((obs[0], obs[1], a, p))
            obs, r, term, trunc, info = env.step(np.array([a], dtype=np.float32))
            if term or trunc:
                break
    x = np.array(rows)
    cgm, mean30, a, p = x.T
    d = a - p
    basal = env.basal_u_per_min
    print(f"{patient} λ={lam}: steps {len(x)}, mean CGM {cgm.mean():.1f}, mean dose {a.mean()*1e3:.2f}e-3, pi_priori's dose on the same states {p.mean()*1e3:.2f}e-3 U/min; departure mean {d.mean()*1e3:+.2f}e-3 (adds {np.mean(d>1e-9)*100:.0f} % of steps, cuts {np.mean(d<-1e-9)*100:.0f} %)")
    for lo, hi in bands:
        m = (cgm >= lo) & (cgm < hi)
        if m.sum() == 0: continue
        for name, t in (("falling", mean30 > cgm), ("rising/flat", mean30 <= cgm)):
            mm = m & t
            if mm.sum() == 0: continue
            print(f"   {lo:>3}-{hi if hi<1e8 else '':<4} {name:<11} time {mm.mean()*100:5.1f} %  departure {d[mm].mean()*1e3:+6.2f}e-3 U/min  adds {np.mean(d[mm]>1e-9)*100:3.0f} %  cuts {np.mean(d[mm]<-1e-9)*100:3.0f} %  (share of the total departure {d[mm].sum()/d.sum()*100 if d.sum()!=0 else float('nan'):+6.0f} %)")
