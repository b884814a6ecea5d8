#!/usr/bin/env python3
"""The twin's meals (docs/decisions/0043-the-twins-meals.md): one row per (world, twin
meals, patient) from `trainer twin-check` outputs: the largest |Δ mean CGM| and |Δ TBR|
over the policies near the records' doses (the scheduled basal and the PIDs), the median
and largest |Δ reward| there (% of the truth's), Spearman over all policies.

Usage: twin-meals-summary.py LABEL=DIR [LABEL=DIR ...]   (DIR holds check.json)
"""
import json
import statistics
import sys

print("| world / twin's meals | patient | max \\|Δ mean CGM\\| near the data (mg/dL) | max \\|Δ TBR\\| near (points) "
      "| \\|Δ reward\\| near: median / max (%) | Spearman (all 11) |")
print("|---|---|---|---|---|---|")
for arg in sys.argv[1:]:
    label, path = arg.split("=", 1)
    for row in json.load(open(f"{path}/check.json")):
        near = [p for p in row["policies"] if "×" not in p["truth"]["policy"]]
        cgm = max(abs(p["twin"]["point"]["mean_cgm_mg_dl"] - p["truth"]["mean_cgm_mg_dl"]) for p in near)
        tbr = max(abs(p["twin"]["point"]["tbr_pct"] - p["truth"]["tbr_pct"]) for p in near)
        rew = [abs(p["twin"]["point"]["reward_median"] / p["truth"]["reward_median"] - 1) * 100 for p in near]
        print(f"| {label} | {row['patient']} | {cgm:.1f} | {tbr:.2f} | {statistics.median(rew):.1f} / {max(rew):.1f} "
              f"| {row['spearman']:.2f} |")
