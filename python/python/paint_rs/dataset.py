"""PAINT-rs dataset folders (``sim-server generate``, ``trainer record``, ``trainer dataset``)
as numpy arrays, the layout offline-RL libraries (d3rlpy, CORL, Minari) read."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import gymnasium as gym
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


def episodes(data: dict) -> list:
    """The transitions of :func:`load_dataset` split into episodes as Minari and gymnasium
    store them: a list of ``(rows, observations)``, ``rows`` the transitions' indices in
    order and ``observations`` of length ``len(rows) + 1`` (each state, then the last next
    state). An episode breaks where it ends (terminal or timeout), where the episode id
    changes, and where a row's next state is not the following row's state (a gap in a
    person's records)."""
    obs, nxt = data["observations"], data["next_observations"]
    ended = data["terminals"] | data["timeouts"]
    n = len(obs)
    breaks = np.ones(n, dtype=bool)
    if n > 1:
        same_episode = data["episode_ids"][1:] == data["episode_ids"][:-1]
        continuous = np.all(nxt[:-1] == obs[1:], axis=1)
        breaks[:-1] = ended[:-1] | ~same_episode | ~continuous
    out, start = [], 0
    for end in np.flatnonzero(breaks):
        rows = np.arange(start, end + 1)
        out.append((rows, np.concatenate([obs[rows], nxt[rows[-1:]]])))
        start = end + 1
    return out


def to_minari(folder: str | Path, dataset_id: str, patient: str | None = None, description: str | None = None, author: str | None = None):
    """Writes one patient's transitions of a dataset folder as a Minari dataset (HDF5) named
    ``dataset_id`` (``namespace/name-v0``, under ``MINARI_DATASETS_PATH``) and returns it
    (``minari.MinariDataset``). The episodes are :func:`episodes`'; an episode cut by the
    dataset's end or by a gap in the records is truncated there (``truncations``), as the
    dataset's ``timeouts`` mark it. Observations are PAINT's 21 state features in raw units
    (the observation space of ``T1DEnv(observation="features")``), actions the basal in U/min
    within the patient's action range, rewards the dataset's (the Magni reward, or the
    reward model's labels in a relabelled dataset). Needs ``pip install "minari[hdf5]" pillow`` (Minari 0.5's HDF5 storage imports pillow)."""
    try:
        import minari
        from minari.data_collector import EpisodeBuffer
    except ImportError as e:
        raise ImportError(f'to_minari needs Minari with its HDF5 storage: pip install "minari[hdf5]" pillow ({e})') from None
    data = load_dataset(folder, patient)
    entry = data["metadata"]["patient"]
    action_max = float(entry["action_max_u_per_min"])
    buffers = []
    for k, (rows, observations) in enumerate(episodes(data)):
        truncations = data["timeouts"][rows].copy()
        truncations[-1] |= not data["terminals"][rows[-1]]
        buffers.append(
            EpisodeBuffer(
                id=k,
                observations=observations,
                actions=data["actions"][rows],
                rewards=data["rewards"][rows].astype(np.float64),
                terminations=data["terminals"][rows],
                truncations=truncations,
            )
        )
    about = description or (
        f"PAINT-rs dataset {Path(folder).name}: {entry['patient']}, {len(data['rewards'])} transitions of "
        f"{data['metadata'].get('controller', 'recorded doses')}, {data['metadata'].get('step_minutes', 3)}-minute steps; "
        f"observations: PAINT's 21 state features ({', '.join(FEATURES[:2])}, …); actions: basal U/min in [0, {action_max}]"
    )
    return minari.create_dataset_from_buffers(
        dataset_id=dataset_id,
        buffer=buffers,
        observation_space=gym.spaces.Box(-np.inf, np.inf, (len(FEATURES),), np.float32),
        action_space=gym.spaces.Box(0.0, action_max, (1,), np.float32),
        algorithm_name=str(data["metadata"].get("controller", "recorded doses")),
        author=author,
        description=about,
        data_format="hdf5",
    )
