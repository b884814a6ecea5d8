"""Times simglucose 0.2.11 itself, first the bare model (`T1DPatient.step`, the fastest
path it has, with day-A inputs: 50/70/80 g meals and their boluses), then in closed loop, as close to `sim-server bench` as its API
allows: T1DSimEnv with a Dexcom CGM, the Insulet pump, a RandomScenario of meals and its
BBController (basal + meal boluses), one process, one patient after another.
Prints one JSON line per path with patient_minutes_per_s.

Usage: python simglucose_speed.py DAYS PATIENT [PATIENT ...]
"""
import json
import sys
import time
from datetime import datetime, timedelta

from simglucose.actuator.pump import InsulinPump
from simglucose.controller.basal_bolus_ctrller import BBController
from simglucose.patient.t1dpatient import Action, T1DPatient
from simglucose.sensor.cgm import CGMSensor
from simglucose.simulation.env import T1DSimEnv
from simglucose.simulation.scenario_gen import RandomScenario
from simglucose.simulation.sim_engine import SimObj

days = int(sys.argv[1])
patients = sys.argv[2:]
start = datetime(2018, 1, 1, 0, 0, 0)

minutes, elapsed = 0, 0.0
for name in patients:
    p = T1DPatient.withName(name)
    basal = p._params.u2ss * p._params.BW / 6000
    cr = BBController().quest[BBController().quest.Name.str.match(name)].CR.values[0]
    meals = {480: 50.0, 780: 70.0, 1140: 80.0}
    t0 = time.perf_counter()
    for day in range(days):
        for k in range(1440):
            c = meals.get(k, 0.0)
            p.step(Action(CHO=c, insulin=basal + c / cr))
    elapsed += time.perf_counter() - t0
    minutes += days * 1440
print(json.dumps({"tool": "simglucose 0.2.11", "path": "T1DPatient.step (bare model)",
                  "patients": len(patients), "days": days, "threads": 1,
                  "patient_minutes": minutes, "wall_s": elapsed,
                  "patient_minutes_per_s": minutes / elapsed}))

total_minutes = 0
elapsed = 0.0
for i, name in enumerate(patients):
    env = T1DSimEnv(T1DPatient.withName(name), CGMSensor.withName("Dexcom", seed=i + 1),
                    InsulinPump.withName("Insulet"), RandomScenario(start_time=start, seed=i + 1))
    sim = SimObj(env, BBController(), timedelta(days=days), animate=False, path=None)
    t0 = time.perf_counter()
    sim.simulate()
    elapsed += time.perf_counter() - t0
    total_minutes += days * 1440
print(json.dumps({"tool": "simglucose 0.2.11", "path": "SimObj closed loop", "patients": len(patients), "days": days,
                  "threads": 1, "patient_minutes": total_minutes, "wall_s": elapsed,
                  "patient_minutes_per_s": total_minutes / elapsed}))
