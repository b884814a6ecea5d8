"""The env driven by simglucose's own scripted day reproduces simglucose's trajectory (issue 41).

The reference files (``sim-server/tests/golden/``, copies of
``shared/reference/simglucose/trajectories/``) are simglucose 0.2.11's ``T1DPatient`` under a
constant scheduled basal, boluses of carbs/CR in each meal's minute and meals of 50, 70 and
80 g at 08:00, 13:00 and 19:00. Through the env that is: the ``spec`` preset with the meals
scripted, no sensor noise, no pump rounding, no compression lows, the bolus calculator without its carb error
or correction term, and the scheduled basal as every action. ``info["bg_mg_dl"]`` (Gsub,
float64) must match the reference's Gsub at the end of every 3-minute step to 1e-6 mg/dL,
as the Rust golden test requires of the model alone.
"""

import csv
from pathlib import Path

import numpy as np
import pytest

import paint_rs

GOLDEN = Path(__file__).resolve().parents[2] / "sim-server" / "tests" / "golden"


@pytest.mark.parametrize("patient", ["adolescent#006", "adult#003", "child#004"])
def test_the_env_on_simglucoses_scripted_day_reproduces_its_trajectory(patient, tmp_path):
    meals = tmp_path / "meals.csv"
    meals.write_text("minute,carbs_g\n480,50\n780,70\n1140,80\n")
    sim = {
        "episode": {"days": 1},
        "scenario": {"kind": "scripted", "file": str(meals), "repeat_daily": False},
        "sensor": {"noise": False},
        "pump": {"quantise": False},
        "bolus": {"carb_estimate_error": 0.0, "correction": False},
        "compression_lows": {"probability_per_step": 0.0},
    }
    env = paint_rs.T1DEnv(patient=patient, preset="spec", sim=sim)
    env.reset(seed=0)
    with (GOLDEN / f"{patient.replace('#', '_')}_dayA.csv").open(newline="") as f:
        gsub = np.array([float(r["Gsub_mg_dL"]) for r in csv.DictReader(f)])
    got, carbs = [], 0.0
    for _ in range(480):
        _, _, terminated, truncated, info = env.step(np.array([env.basal_u_per_min]))
        got.append(info["bg_mg_dl"])
        carbs += info["carbs_g"]
        assert not terminated
    assert truncated, "one day is the episode"
    assert carbs == 200.0
    worst = np.max(np.abs(np.array(got) - gsub[2::3]))
    assert worst <= 1e-6, f"{patient}: max |ΔGsub| = {worst:.3e} mg/dL"
    assert np.ptp(got) > 50.0, "the meals move the trajectory (the comparison can fail)"


def test_bad_sim_settings_are_clear_errors():
    with pytest.raises(ValueError, match="sim must be a dict"):
        paint_rs.T1DEnv(sim="sensor.noise = false")
    with pytest.raises(ValueError, match="scenario.file"):
        paint_rs.T1DEnv(sim={"scenario": {"kind": "scripted"}})
    with pytest.raises(ValueError, match="unknown field"):
        paint_rs.T1DEnv(sim={"sensor": {"nois": False}})
