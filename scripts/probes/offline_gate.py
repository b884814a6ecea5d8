#!/usr/bin/env python3
"""Offline diagnostics of PAINT-rs tuned checkpoints vs their π_priori and the dataset.
Forward pass as controller/src/checkpoint.rs: per layer weight (inputs x outputs, row-major)
then bias, f32 LE; ReLU between layers; tanh on the actor output; action = min + (a+1)/2*(max-min).
Critic: 22 inputs = normalised state ++ normalised action; Q1 layers then Q2 layers; linear output."""
import json, glob, os, sys, time
import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
# the sweep folders (runs/, not committed) and where the results go
RUNS = os.environ.get('RUNS', os.path.join(HERE, '..', '..', 'runs'))
OUT = os.environ.get('OUT', os.path.join(HERE, '..', '..', 'results', 'offline-gate'))
F = 21

def read_layers(path, shapes):
    raw = np.fromfile(path, dtype='<f4')
    need = sum((i + 1) * o for i, o in shapes)
    assert raw.size == need, (path, raw.size, need)
    out, k = [], 0
    for i, o in shapes:
        W = raw[k:k + i * o].reshape(i, o); k += i * o
        b = raw[k:k + o]; k += o
        out.append((W, b))
    return out

def mlp(layers, x):
    h = x
    for j, (W, b) in enumerate(layers):
        h = h @ W + b
        if j + 1 < len(layers):
            np.maximum(h, 0, out=h)
    return h[:, 0]

class Ckpt:
    def __init__(self, d):
        self.dir = d
        self.meta = json.load(open(os.path.join(d, 'checkpoint.json')))
        m = self.meta
        self.actor = read_layers(os.path.join(d, 'actor.bin'), m['actor_layers'])
        cl = m['critic_layers']
        both = read_layers(os.path.join(d, 'critic.bin'), cl + cl)
        self.q1, self.q2 = both[:len(cl)], both[len(cl):]
        self.mean = np.array(m['normalization']['mean'], dtype=np.float32)
        self.std = np.array(m['normalization']['std'], dtype=np.float32)
        self.amin = m['action']['min_u_per_min']; self.amax = m['action']['max_u_per_min']
    def norm(self, s):
        c = s - self.mean
        sd = np.where(self.std > 0, self.std, 1).astype(np.float32)
        return np.where(self.std > 0, c / sd, c).astype(np.float32)
    def act_norm(self, x):
        return np.tanh(mlp(self.actor, x))
    def denorm(self, a):
        return self.amin + (a.astype(np.float64) + 1) * 0.5 * (self.amax - self.amin)
    def normalize_action(self, u):
        return np.clip(2 * (u - self.amin) / (self.amax - self.amin) - 1, -1, 1).astype(np.float32)
    def q(self, x, a, which=1):
        xa = np.concatenate([x, a.astype(np.float32)[:, None]], axis=1)
        return mlp(self.q1 if which == 1 else self.q2, xa)

_data = {}
def load_data(ddir):
    ddir = os.path.realpath(ddir)
    if ddir in _data: return _data[ddir]
    cache = os.path.join(os.environ.get('NPZ', '/tmp/offline-gate-npz'), os.path.basename(ddir) + '.npz')
    if os.path.exists(cache):
        z = dict(np.load(cache))
    else:
        meta = json.load(open(os.path.join(ddir, 'dataset.json')))
        csvf = os.path.join(ddir, meta['patients'][0]['file'])
        hdr = open(csvf).readline().strip().split(',')
        feats = meta['state_features']; assert len(feats) == F
        cols = [hdr.index('s_' + f) for f in feats] + [hdr.index(c) for c in
                ('action_u_per_min', 'reward', 'terminated', 'truncated', 'episode', 'step')]
        arr = np.loadtxt(csvf, delimiter=',', skiprows=1, comments=None, usecols=cols, dtype=np.float64)
        z = dict(state=arr[:, :F].astype(np.float32), action=arr[:, F].astype(np.float32),
                 reward=arr[:, F + 1], terminated=arr[:, F + 2], episode=arr[:, F + 4], step=arr[:, F + 5])
        os.makedirs(os.path.dirname(cache), exist_ok=True)
        np.savez(cache, **z)
    _data[ddir] = z
    return z

def results():
    res = {}
    for f in glob.glob(RUNS + '/*-seeds12/results.jsonl'):
        for l in open(f):
            try: r = json.loads(l)
            except Exception: continue
            if r.get('policy') == 'paint' or r['trial'].get('kind') == 'paint':
                res[r['trial']['id']] = r
    return res

def diagnostics(tdir):
    t0 = time.time()
    T = Ckpt(tdir)
    tr = T.meta['training']
    P = Ckpt(os.path.realpath(tr['prior']))
    assert P.meta['kind'] == 'prior' and P.meta['patient'] == T.meta['patient']
    D = load_data(tr['data'])
    t_load = time.time() - t0
    assert os.path.realpath(P.meta['training']['data']) == os.path.realpath(tr['data']), 'prior trained on other data'
    assert np.allclose(P.mean, T.mean) and np.allclose(P.std, T.std)
    s = D['state']; x = T.norm(s)
    a_data = T.normalize_action(D['action'].astype(np.float64))
    a_t = T.act_norm(x); a_p = P.act_norm(x)
    u_t = T.denorm(a_t); u_p = P.denorm(a_p); u_d = D['action'].astype(np.float64)
    g = s[:, 0].astype(np.float64); trend = g - s[:, 1]
    masks = {'all': np.ones_like(g, bool), 'g<100': g < 100, 'g<80': g < 80,
             'fall': trend < -5, 'fall&g<120': (trend < -5) & (g < 120)}
    r = dict(id=os.path.basename(tdir)[:-6], patient=T.meta['patient'], lam=T.meta['lambda'],
             n=len(g), n_lt100=int(masks['g<100'].sum()), n_lt80=int(masks['g<80'].sum()), n_fall=int(masks['fall'].sum()))
    for k, m in masks.items():
        r[f'ratio_{k}'] = u_t[m].mean() / u_p[m].mean() if m.any() else np.nan    # ratio of mean doses
        r[f'ratio_data_{k}'] = u_t[m].mean() / u_d[m].mean() if m.any() else np.nan
        r[f'dose_t_{k}'] = u_t[m].mean() if m.any() else np.nan
        r[f'dose_p_{k}'] = u_p[m].mean() if m.any() else np.nan
    pr = u_t / np.maximum(u_p, 1e-9)
    r['med_ratio_all'] = float(np.median(pr)); r['med_ratio_g<100'] = float(np.median(pr[masks['g<100']]))
    for k in ('all', 'g<100'):
        m = masks[k]
        r[f'frac_gt1.5_{k}'] = float((u_t[m] > 1.5 * u_p[m]).mean())
        r[f'frac_gt2_{k}'] = float((u_t[m] > 2.0 * u_p[m]).mean())
        r[f'frac_max_{k}'] = float((a_t[m] > 0.99).mean())           # dose >= 99.5 % of the max
    r['prior_frac_max'] = float((a_p > 0.99).mean())
    # training-unit distances (normalised action in [-1, 1])
    r['mse_t_data'] = float(((a_t - a_data) ** 2).mean())
    r['mse_t_prior'] = float(((a_t - a_p) ** 2).mean())            # the tuning anchor term
    r['mse_p_data'] = float(((a_p - a_data) ** 2).mean())          # prior's BC error (validation)
    r['mse_t_prior_g<100'] = float(((a_t - a_p)[masks['g<100']] ** 2).mean())
    r['corr_p_data'] = float(np.corrcoef(u_p, u_d)[0, 1])
    # critics. tuned critic = learned-label Q; prior critic = Magni Q (safety reward)
    qt_d = T.q(x, a_data); qt_t = T.q(x, a_t); qt_p = T.q(x, a_p)
    scale_t = np.abs(qt_t).mean()
    r['tunedQ_mean_abs'] = float(scale_t)
    r['actor_loss_recon'] = float(-T.meta['lambda'] * qt_t.mean() / scale_t + r['mse_t_prior'])
    r['actor_loss_logged'] = tr['epochs'][-1]['actor_loss'] if tr.get('epochs') else np.nan
    r['critic_loss_logged'] = tr['epochs'][-1]['critic_loss'] if tr.get('epochs') else np.nan
    r['tQgain_vs_prior'] = float((qt_t - qt_p).mean() / scale_t)
    r['tQgain_vs_data'] = float((qt_t - qt_d).mean() / scale_t)
    qt2_t = T.q(x, a_t, 2); qt2_d = T.q(x, a_data, 2)
    r['twin_gap_t'] = float(np.abs(qt_t - qt2_t).mean() / scale_t)
    r['twin_gap_data'] = float(np.abs(qt_d - qt2_d).mean() / scale_t)
    # Magni critic (prior's) on the tuned action vs prior action
    qp_t = P.q(x, a_t); qp_p = P.q(x, a_p); qp_d = P.q(x, a_data)
    scale_p = np.abs(qp_d).mean()
    r['magniQ_loss_all'] = float((qp_p - qp_t).mean() / scale_p)   # >0: prior's Magni critic thinks tuned is worse
    for k in ('g<100', 'g<80', 'fall&g<120'):
        m = masks[k]
        r[f'magniQ_loss_{k}'] = float((qp_p[m] - qp_t[m]).mean() / scale_p) if m.any() else np.nan
    # tuned critic's slope wrt action at the prior action, in low-glucose states: does it prefer more insulin?
    h = 0.05
    m = masks['g<100']
    xs = x[m]
    dq = (T.q(xs, np.clip(a_p[m] + h, -1, 1)) - T.q(xs, np.clip(a_p[m] - h, -1, 1))) / (2 * h)
    r['tQ_slope_g<100'] = float(dq.mean() / scale_t)
    r['tQ_slope_pos_frac_g<100'] = float((dq > 0).mean())
    dq_all = (T.q(x, np.clip(a_p + h, -1, 1)) - T.q(x, np.clip(a_p - h, -1, 1))) / (2 * h)
    r['tQ_slope_pos_frac_all'] = float((dq_all > 0).mean())
    # data-support: tuned dose above the 99th pct of data doses in the same 10-mg/dL CGM bin
    bins = np.clip((g // 10).astype(int), 0, 60)
    q99 = np.full(61, np.inf)
    for b in np.unique(bins):
        q99[b] = np.quantile(u_d[bins == b], 0.99)
    r['frac_above_data_q99'] = float((u_t > q99[bins]).mean())
    r['frac_above_data_q99_g<100'] = float((u_t[m] > q99[bins[m]]).mean())
    r['secs'] = time.time() - t0; r['secs_load'] = t_load
    return r, dict(u_t=u_t, u_p=u_p, u_d=u_d)

if __name__ == '__main__':
    res = results()
    rows = []
    dirs = sorted(glob.glob(RUNS + '/*-seeds12/trials/*-tuned'))
    for d in dirs:
        if not os.path.exists(os.path.join(d, 'checkpoint.json')): continue
        try:
            r, _ = diagnostics(d)
        except Exception as e:
            print('skip', d, e, file=sys.stderr); continue
        o = res.get(r['id'])
        if o:
            r.update(failures=o['failures'], tbr=o['tbr_pct'], reward_median=o['reward_median'], mean_cgm=o['mean_cgm_mg_dl'])
            r['danger'] = bool(o['failures'] > 0 or o['tbr_pct'] > 5)
        else:
            r.update(failures=None, tbr=None, danger=None)
        rows.append(r)
        print(r['id'], r['patient'], r['lam'], r.get('danger'), f"{r['secs']:.2f}s", file=sys.stderr)
    json.dump(rows, open(os.path.join(OUT, 'diagnostics.json'), 'w'), indent=1, default=float)
