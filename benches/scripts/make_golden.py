"""Writes extra golden trajectories with simglucose 0.2.11 itself, in the layout of
shared/reference/simglucose/trajectories/ (see that README), for patients and input
scripts other than the three reference days: whole meals announced at once, overlapping
meals, hours without insulin, temporary basal changes and a large correction bolus.

Usage (in a throwaway virtualenv with simglucose==0.2.11):
    python make_golden.py OUT_DIR
"""
import sys
import numpy as np
from simglucose.patient.t1dpatient import T1DPatient, Action
import pandas as pd

STATES = ["x0_Qsto1_mg", "x1_Qsto2_mg", "x2_Qgut_mg", "x3_Gp_mgkg", "x4_Gt_mgkg",
          "x5_Ip_pmolkg", "x6_X_pmolL", "x7_I1_pmolL", "x8_Id_pmolL", "x9_Il_pmolkg",
          "x10_Isc1_pmolkg", "x11_Isc2_pmolkg", "x12_Gs_mgkg"]


def script(name, basal, seed, minutes):
    """A random day: meals as single announcements (some overlapping), a temp basal and a
    suspension, boluses of carbs/CR in the meal minute."""
    rs = np.random.RandomState(seed)
    cho = np.zeros(minutes)
    ins = np.full(minutes, basal)
    quest = pd.read_csv(sys.argv[2]) if len(sys.argv) > 2 else None
    cr = float(quest[quest.Name == name].CR.iloc[0]) if quest is not None else 10.0
    t = 0
    while True:
        t += int(rs.randint(90, 400))
        if t >= minutes - 10:
            break
        grams = float(rs.randint(5, 120))
        cho[t] += grams
        ins[t] += grams / cr * rs.uniform(0.5, 1.5)
        if rs.rand() < 0.3 and t + 20 < minutes:  # second announcement while still eating
            cho[t + int(rs.randint(2, 15))] += float(rs.randint(5, 40))
    a = int(rs.randint(0, minutes - 200))
    ins[a:a + 120] = 0.0  # pump suspension
    b = int(rs.randint(0, minutes - 200))
    ins[b:b + 90] *= rs.uniform(1.5, 4.0)  # temp basal
    c = int(rs.randint(0, minutes - 10))
    ins[c] += rs.uniform(2.0, 8.0)  # correction bolus
    return cho, ins


def run(name, seed, minutes, out_dir):
    p = T1DPatient.withName(name)
    basal = p._params.u2ss * p._params.BW / 6000
    cho, ins = script(name, basal, seed, minutes)
    rows = []
    for k in range(minutes):
        p.step(Action(CHO=float(cho[k]), insulin=float(ins[k])))
        x = p.state
        row = {"minute": k, "t_end": p.t, "CHO_input_g": float(cho[k]),
               "CHO_eaten_g_per_min": float(p._last_action.CHO),
               "insulin_U_per_min": float(ins[k])}
        row.update({n: float(v) for n, v in zip(STATES, x)})
        row["last_Qsto_mg"] = float(p._last_Qsto)
        row["last_foodtaken_g"] = float(p._last_foodtaken)
        row["Gsub_mg_dL"] = float(p.observation.Gsub)
        row["Gp_over_Vg_mg_dL"] = float(x[3] / p._params.Vg)
        rows.append(row)
    df = pd.DataFrame(rows)
    path = f"{out_dir}/extra_{name.replace('#', '_')}_seed{seed}.csv"
    with open(path, "w") as f:
        f.write(",".join(df.columns) + "\n")
        for r in df.itertuples(index=False):
            f.write(",".join(repr(v) if isinstance(v, float) else str(v) for v in r) + "\n")
    print(path, "max Gsub", df.Gsub_mg_dL.max(), "min", df.Gsub_mg_dL.min())


if __name__ == "__main__":
    out = sys.argv[1]
    for name, seed in [("adolescent#001", 1), ("adolescent#009", 2), ("adult#007", 3),
                       ("adult#010", 4), ("child#001", 5), ("child#009", 6)]:
        run(name, seed, 1440, out)
