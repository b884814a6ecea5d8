"""PAINT-rs dataset folders (``sim-server generate``, ``trainer record``, ``trainer dataset``)
as numpy arrays, the layout offline-RL libraries (d3rlpy, CORL, Minari) read."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from . import _native

FEATURES = list(_native.FEATURE_NAMES)


def load_dataset(folder: str | Path, patient: str | None = None) -> dict:
    """One patient's transitions (the only one, or ``patient``) from a dataset folder.

    Returns a dict of arrays: ``observations`` and ``next_observations`` (n, 21) float32,
    ``actions`` (n, 1) float32 (U/min), ``rewards`` (n,) float32 (the Magni reward),
    ``terminals`` and ``timeouts`` (n,) bool, ``episode_ids`` and ``steps`` (n,) int64, and
    ``metadata``, the sidecar (``dataset.json``) with the patient's entry.
    """
    folder = Path(folder)
    sidecar_path = folder / "dataset.json"
    if not sidecar_path.is_file():
        raise FileNotFoundError(f"{folder}: no dataset.json; not a dataset folder (sim-server generate writes one)")
    sidecar = json.loads(sidecar_path.read_text())
    entries = sidecar.get("patients", [])
    if patient is None:
        if len(entries) != 1:
            names = ", ".join(e["patient"] for e in entries)
            raise ValueError(f"{folder} holds {len(entries)} patients ({names}); pass patient=")
        entry = entries[0]
    else:
        wanted = patient.replace("_", "#")
        found = [e for e in entries if e["patient"] == wanted]
        if not found:
            names = ", ".join(e["patient"] for e in entries)
            raise ValueError(f"{folder}: no data for patient '{patient}' (it has {names})")
        entry = found[0]
    path = folder / entry["file"]
    with path.open(newline="") as f:
        reader = csv.reader(f)
        header = next(reader)
        rows = [r for _, r in zip(range(int(entry["rows"])), reader)]
    if len(rows) < int(entry["rows"]):
        raise ValueError(f"{path}: {len(rows)} rows, but dataset.json promises {entry['rows']}; the file is truncated")
    at = {name: i for i, name in enumerate(header)}
    missing = [c for c in ["episode", "step", "action_u_per_min", "reward", "terminated", "truncated"] if c not in at]
    missing += [f"s_{n}" for n in FEATURES if f"s_{n}" not in at] + [f"next_{n}" for n in FEATURES if f"next_{n}" not in at]
    if missing:
        raise ValueError(f"{path}: columns missing: {', '.join(missing)}")

    def column(name: str, dtype) -> np.ndarray:
        try:
            return np.array([r[at[name]] for r in rows], dtype=dtype)
        except ValueError as e:
            raise ValueError(f"{path}: column {name}: {e}") from None

    def block(prefix: str) -> np.ndarray:
        return np.stack([column(f"{prefix}{n}", np.float32) for n in FEATURES], axis=1)

    out = {
        "observations": block("s_"),
        "actions": column("action_u_per_min", np.float32).reshape(-1, 1),
        "rewards": column("reward", np.float32),
        "next_observations": block("next_"),
        "terminals": column("terminated", np.int8).astype(bool),
        "timeouts": column("truncated", np.int8).astype(bool),
        "episode_ids": column("episode", np.int64),
        "steps": column("step", np.int64),
    }
    for name in ("observations", "next_observations", "actions", "rewards"):
        if not np.all(np.isfinite(out[name])):
            raise ValueError(f"{path}: {name} holds a value that is not a finite number")
    out["metadata"] = {k: v for k, v in sidecar.items() if k != "patients"} | {"patient": entry}
    return out
