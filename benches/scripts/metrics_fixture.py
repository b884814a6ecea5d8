"""Writes the independent-implementation fixture for the metrics test: glycaemic metrics of
a CGM trace computed by the PyPI package iglu-python (a port of the R package iglu).

Usage (in a throwaway virtualenv with iglu-python installed):
    python metrics_fixture.py TRACE.csv OUT.json
TRACE.csv needs a column cgm_mg_dl.
"""
import json
import sys
from importlib.metadata import version

import iglu_python as iglu
import pandas as pd

trace = pd.read_csv(sys.argv[1])
gl = trace["cgm_mg_dl"].astype(float)
scalar = lambda v: float(v)  # iglu returns floats for a Series input
out = {
    "provenance": f"iglu-python {version('iglu-python')} (PyPI), run once by "
                  "benches/scripts/metrics_fixture.py on tests/fixtures/metrics_trace.csv; "
                  "sd_glu and cv_glu use the sample SD (ddof = 1)",
    "n": int(len(gl)),
    **{k: float(v) for k, v in iglu.in_range_percent(gl, target_ranges=[[70, 180]]).items()},
    **{k: float(v) for k, v in iglu.below_percent(gl, targets_below=[54, 70]).items()},
    **{k: float(v) for k, v in iglu.above_percent(gl, targets_above=[180, 250]).items()},
    "mean_glu": scalar(iglu.mean_glu(gl)),
    "sd_glu_sample": scalar(iglu.sd_glu(gl)),
    "cv_glu_sample": scalar(iglu.cv_glu(gl)),
    "gmi": scalar(iglu.gmi(gl)),
    "lbgi": scalar(iglu.lbgi(gl)),
    "hbgi": scalar(iglu.hbgi(gl)),
}
with open(sys.argv[2], "w") as f:
    json.dump(out, f, indent=2)
    f.write("\n")
print(json.dumps(out, indent=2))
