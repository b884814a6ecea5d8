"""The high guard's rules (docs/decisions/0044-the-high-guard.md), from committed rows.

Usage (from the repository root): python3 scripts/probes/high-guard-rule.py

Per (patient, target, seed) the slider's reach inside its safe range (the lowest mean CGM
at target 100, the highest at target 200; the safe range as each report states it) with
the high guard (results/slider-high-guard/, and seeds-0-1/ when there) against its control
without it (seed 2: results/slider-step/q1/, results/slider-guard/control/ and
control-200/; seeds 0-1: results/slider-high-guard/control-seeds-0-1/), and the failed
episodes on each curve. Prints the table, seed 2's rule (every pair within 3 mg/dL or
further, no failed episode with the guard) and, when seeds 0-1 are there, the A/B's rule
(the median of all pairs' differences ≥ −1.0 mg/dL, no failed episode with the guard)."""
import collections, json, os, re, statistics

R = "results"


def load(folders):
    safe, curves = {}, collections.defaultdict(list)
    for d in folders:
        rows, report = f"{R}/{d}/results.jsonl", f"{R}/{d}/report/report.md"
        if not (os.path.exists(rows) and os.path.exists(report)):
            continue
        for m in re.finditer(r"^(\S+), seed (\d+), target (\d+): the slider's mean CGM against λ, the safe range to λ = ([0-9.]+)",
                             open(report).read(), re.M):
            safe[(m.group(1), f"target{m.group(3)}", int(m.group(2)))] = float(m.group(4))
        for line in open(rows):
            r = json.loads(line)
            t = r["trial"]
            if t["kind"] != "pid":
                curves[(t["patient"], t["preference"], t["seed"])].append((t["lambda"], r))
    out = {}
    for k, pts in curves.items():
        s = safe.get(k)
        inside = [r["mean_cgm_mg_dl"] for lam, r in pts if s is not None and lam <= s + 1e-9]
        if inside:
            out[k] = (s, min(inside) if k[1] == "target100" else max(inside), sum(r["failures"] for _, r in pts))
    return out


guard = load(["slider-high-guard", "slider-high-guard/seeds-0-1"])
control = load(["slider-step/q1", "slider-guard/control", "slider-guard/control-200", "slider-high-guard/control-seeds-0-1"])
print("| patient | target | seed | control: safe to λ, reach, failed episodes on the curve | high guard: safe to λ, reach, failed | further with the guard (mg/dL) |")
print("|---|---|---|---|---|---|")
diff = {}
for k in sorted(set(guard) & set(control), key=lambda k: (k[2], k[0], k[1])):
    (cs, cr, cf), (gs, gr, gf) = control[k], guard[k]
    diff[k] = (cr - gr) if k[1] == "target100" else (gr - cr)
    print(f"| {k[0]} | {k[1][6:]} | {k[2]} | {cs:g}, {cr:.1f}, {cf} | {gs:g}, {gr:.1f}, {gf} | {diff[k]:+.1f} |")
s2 = [k for k in diff if k[2] == 2]
if s2:
    ok = all(diff[k] >= -3.0 for k in s2) and all(guard[k][2] == 0 for k in s2)
    print(f"\nseed 2's rule (each pair within 3 mg/dL or further, no failed episode with the guard): {'passed' if ok else 'not passed'}")
if any(k[2] != 2 for k in diff):
    med = statistics.median(diff.values())
    ok = med >= -1.0 and all(guard[k][2] == 0 for k in diff)
    print(f"the A/B's rule over {len(diff)} pairs (median ≥ −1.0 mg/dL, no failed episode with the guard): median {med:+.2f}, {'passed' if ok else 'not passed'}")
