"""TD3+BC update throughput in PyTorch, the same update as trainer's burn code (SPEC §5):
actor 21->256->256->1 (tanh), twin critics 22->256->256->1, batch 256, Adam 3e-4, policy
update and soft target update (tau 5e-3) every 2nd critic update, target smoothing noise
0.2 clipped to 0.5, n-step targets from pre-generated batches.

    python td3_torch.py UPDATES WARMUP THREADS   ->  one JSON line
"""
import copy
import json
import sys
import time

import torch
import torch.nn as nn
import torch.nn.functional as F

updates, warmup, threads = (int(a) for a in sys.argv[1:4])
torch.set_num_threads(threads)
torch.manual_seed(0)
S, B = 21, 256


def mlp(i, o):
    return nn.Sequential(nn.Linear(i, 256), nn.ReLU(), nn.Linear(256, 256), nn.ReLU(), nn.Linear(256, o))


actor = mlp(S, 1)
q1, q2 = mlp(S + 1, 1), mlp(S + 1, 1)
actor_t, q1_t, q2_t = copy.deepcopy(actor), copy.deepcopy(q1), copy.deepcopy(q2)
aopt = torch.optim.Adam(actor.parameters(), lr=3e-4)
copt = torch.optim.Adam(list(q1.parameters()) + list(q2.parameters()), lr=3e-4)
batches = [
    (torch.randn(B, S), torch.rand(B, 1) * 2 - 1, torch.randn(B, 1) * 0.01, torch.full((B, 1), 0.99), torch.randn(B, S))
    for _ in range(16)
]


def update(k):
    s, a, r, d, s2 = batches[k % 16]
    with torch.no_grad():
        noise = (torch.randn_like(a) * 0.2).clamp(-0.5, 0.5)
        a2 = (torch.tanh(actor_t(s2)) + noise).clamp(-1, 1)
        x2 = torch.cat([s2, a2], 1)
        y = r + d * torch.min(q1_t(x2), q2_t(x2))
    x = torch.cat([s, a], 1)
    closs = F.mse_loss(q1(x), y) + F.mse_loss(q2(x), y)
    copt.zero_grad()
    closs.backward()
    copt.step()
    if k % 2 == 1:
        pi = torch.tanh(actor(s))
        q = q1(torch.cat([s, pi], 1))
        aloss = -2.5 * q.mean() / q.abs().mean().detach() + F.mse_loss(pi, a)
        aopt.zero_grad()
        aloss.backward()
        aopt.step()
        with torch.no_grad():
            for net, tgt in ((actor, actor_t), (q1, q1_t), (q2, q2_t)):
                for p, pt in zip(net.parameters(), tgt.parameters()):
                    pt.mul_(1 - 5e-3).add_(p, alpha=5e-3)


for k in range(warmup):
    update(k)
t0 = time.perf_counter()
for k in range(updates):
    update(k)
dt = time.perf_counter() - t0
print(json.dumps({"impl": "pytorch", "version": torch.__version__, "threads": threads, "updates": updates,
                  "seconds": dt, "updates_per_s": updates / dt}))
