import json, glob, os, sys, time
import numpy as np
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from offline_gate import Ckpt, load_data, results, RUNS, OUT
res = results()
ids = sys.argv[1:]
rows = []
for d in sorted(glob.glob(RUNS + '/*-seeds12/trials/*-tuned')):
    t0 = time.time()
    T = Ckpt(d); tr = T.meta['training']; P = Ckpt(os.path.realpath(tr['prior'])); D = load_data(tr['data'])
    s = D['state']; x = T.norm(s); g = s[:, 0]
    a_t = T.act_norm(x); a_p = P.act_norm(x)
    u_t = T.denorm(a_t); u_p = P.denorm(a_p); u_d = D['action']
    id = os.path.basename(d)[:-6]; o = res[id]
    r = dict(id=id, patient=T.meta['patient'], lam=T.meta['lambda'], fail=o['failures'], tbr=o['tbr_pct'],
             cl_basal=o['mean_basal_u_per_min'], danger=bool(o['failures'] > 0 or o['tbr_pct'] > 5))
    r['cl_basal_over_data'] = o['mean_basal_u_per_min'] / float(u_d.mean())
    r['prior_over_data'] = float(u_p.mean() / u_d.mean())
    # sensitivities: finite differences in raw units
    def du(feat, step):
        s2 = s.copy(); s2[:, feat] += step
        return (T.denorm(T.act_norm(T.norm(s2))) - u_t), (P.denorm(P.act_norm(P.norm(s2))) - u_p)
    # cgm: shift current cgm and the 0-30 window by -10 mg/dL  -> dose change (should be negative sign: lower glucose -> less insulin)
    s2 = s.copy(); s2[:, 0] -= 10; s2[:, 1] -= 10
    dt = T.denorm(T.act_norm(T.norm(s2))) - u_t; dp = P.denorm(P.act_norm(P.norm(s2))) - u_p
    low = g < 120
    r['dose_up_when_g_drops10_frac_t'] = float((dt[low] > 0).mean()); r['dose_up_when_g_drops10_frac_p'] = float((dp[low] > 0).mean())
    r['dU_per_-10mg_rel_t'] = float(dt[low].mean() / u_p[low].mean()); r['dU_per_-10mg_rel_p'] = float(dp[low].mean() / u_p[low].mean())
    iob_sd = float(s[:, 17].std())
    dt, dp = du(17, iob_sd)
    r['dU_per_iob_sd_rel_t'] = float(dt.mean() / u_p.mean()); r['dU_per_iob_sd_rel_p'] = float(dp.mean() / u_p.mean())
    # input-gradient norm of the normalised action wrt normalised state (finite differences)
    h = 0.05; G = np.zeros(len(x)); Gp = np.zeros(len(x))
    for k in range(x.shape[1]):
        if T.std[k] == 0: continue
        x2 = x.copy(); x2[:, k] += h
        G += ((T.act_norm(x2) - a_t) / h) ** 2; Gp += ((P.act_norm(x2) - a_p) / h) ** 2
    r['gradnorm_t'] = float(np.sqrt(G).mean()); r['gradnorm_p'] = float(np.sqrt(Gp).mean())
    r['gradnorm_ratio'] = r['gradnorm_t'] / r['gradnorm_p']
    # worst (cgm 20-mg/dL bin x trend sign) cell: max ratio of mean doses, cells with >= 200 states
    tr_ = s[:, 0] - s[:, 1]
    cell = np.clip((g // 20).astype(int), 0, 20) * 2 + (tr_ < 0)
    worst = 0; wc = None
    for c in np.unique(cell):
        m = cell == c
        if m.sum() < 200: continue
        rr = u_t[m].mean() / u_p[m].mean()
        if rr > worst: worst, wc = rr, (int(c // 2) * 20, 'fall' if c % 2 else 'rise')
    r['worst_cell_ratio'] = float(worst); r['worst_cell'] = wc
    # dose curve by cgm bin
    r['curve'] = {int(b): (float(u_t[(g >= b) & (g < b + 20)].mean() / u_p[(g >= b) & (g < b + 20)].mean())) for b in range(40, 300, 20) if ((g >= b) & (g < b + 20)).sum() >= 100}
    r['secs'] = time.time() - t0
    rows.append(r)
    print(id, f"{r['secs']:.1f}s", file=sys.stderr)
json.dump(rows, open(os.path.join(OUT, 'extra.json'), 'w'), indent=1)
