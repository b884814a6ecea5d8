"""The high guard served on sliders tuned without it (issue 38, docs/decisions/0044-the-high-guard.md).

Usage (from the repository root, after `cargo build --release`):

    python3 scripts/probes/high-guard-serve.py OUT GUARD_MG_DL RUN_DIR...

For each (patient, preference, seed) slider of the sweep folders RUN_DIR (their
`trials/<id>-tuned` checkpoints: one conditioned actor per group), two copies under OUT: one as
tuned, one with `slider.high_guard_mg_dl = GUARD_MG_DL` written in (served, not trained, with
the guard), each through `trainer lambda-curve` (21 points, the trial's data, seed and PID
target: a BG target's own, else the data's). Prints one line per slider and writes OUT/summary.md:
failed episodes along λ, the safe range, the mean CGM's reach inside it. Resumable (a curve
already written is read back). About 10-20 s a curve on two cores."""
import csv, glob, json, os, subprocess, sys

from probe_checkpoint import copy_checkpoint

out, guard, runs = sys.argv[1], float(sys.argv[2]), sys.argv[3:]
trainer = os.path.join(os.environ.get("CARGO_TARGET_DIR", "/tmp/paint-rs-target"), "release", "trainer")
groups = {}
for run in runs:
    for f in sorted(glob.glob(f"{run}/trials/*-tuned/checkpoint.json")):
        t = json.load(open(f[: -len("-tuned/checkpoint.json")] + ".json"))
        key = (t["patient"], t["preference"], t["seed"])
        groups.setdefault(key, (os.path.dirname(f), t))


def curve(src, name, high, t):
    dst = f"{out}/{name}"
    md = f"{dst}-curve/curve.csv"
    if not os.path.exists(md):
        c = copy_checkpoint(src, dst, safe_lambda_max=None, **({} if high is None else {"high_guard_mg_dl": high}))
        cmd = [trainer, "-q", "lambda-curve", "--data", c["training"]["data"], "--patient", t["patient"],
               "--policy", dst, "--seed", str(t["seed"]), "--points", "21", "--out", f"{dst}-curve"]
        pref = t["preference"] or ""
        if pref.startswith("target"):
            cmd += ["--pid-target", pref[len("target"):]]
        subprocess.run(["nice"] + cmd, check=True)
    safe = json.load(open(f"{dst}/checkpoint.json"))["slider"]["safe_lambda_max"]
    rows = []
    with open(md) as fh:
        for r in csv.DictReader(fh):
            rows.append(r)
    return safe, rows


lines = ["| patient | preference | seed | guard | safe range to λ = | failed episodes along λ (0 … 5) | mean CGM at λ = 0 → range end (lowest, highest inside) |", "|---|---|---|---|---|---|---|"]
for (patient, pref, seed), (src, t) in sorted(groups.items()):
    for name, high in (("tuned", None), (f"high-{guard:g}", guard)):
        tag = f"{patient.replace('#', '_')}-{pref}-s{seed}-{name}"
        safe, rows = curve(src, tag, high, t)
        lam = [(float(r["lambda"]), r) for r in rows if not r["lambda"].startswith("pid")]
        fails = "".join(str(min(9, int(r["failures"]))) for _, r in lam)
        inside = [float(r["mean_cgm_mg_dl"]) for l, r in lam if safe is not None and l <= safe + 1e-9]
        reach = f"{inside[0]:.1f} → {inside[-1]:.1f} ({min(inside):.1f}, {max(inside):.1f})" if inside else "—"
        line = f"| {patient} | {pref} | {seed} | {name} | {safe if safe is not None else '—'} | {fails} | {reach} |"
        print(line, flush=True)
        lines.append(line)
open(f"{out}/summary.md", "w").write("\n".join(lines) + "\n")
