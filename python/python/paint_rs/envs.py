"""gymnasium environments over PAINT-rs's simulator (issue 41).

``T1DEnv`` is one virtual patient; ``T1DVectorEnv`` steps many in Rust, in parallel, with
gymnasium 1.x's next-step autoreset. Both take:

- ``observation``: ``"features"`` (PAINT's 21 state features, raw units; the default) or
  ``"cgm"`` (simglucose's CGM reading alone, mg/dL);
- ``reward``: ``"magni"`` (−Magni risk of the CGM reading, PAINT's; the default) or
  ``"risk_diff"`` (simglucose's default: the previous reading's Kovatchev risk minus the
  current one's);
- ``preset``: the simulation preset, ``"paper"`` (the paper's demonstrator: its meals,
  sensor and bolus calculator; the default) or ``"spec"``; ``episode_days`` and ``cgm_noise``
  override the preset's, and ``sim`` any other setting: a dict laid out as a sim config's
  TOML (``sim-server/presets/``), e.g. ``{"scenario": {"kind": "scripted", "file":
  "meals.csv"}, "bolus": {"correction": False}}``, checked as a config file is.

``info["bg_mg_dl"]`` is the subcutaneous glucose Gsub (float64), what simglucose's env calls
``bg`` and its CGM measures.

The action is the basal rate in U/min within [0, action max] (min(9 × the scheduled basal,
the pump's maximum)). A dose that is not a number or lies outside that range is replaced by
the scheduled basal, the simulator's fail-safe, and ``info["dose_fallback"]`` says so.
``terminated`` is a true BG outside [10, 1000] mg/dL; ``truncated`` the episode's length.
"""

from __future__ import annotations

import json
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from . import _native

_SEED_RANGE = 2**63


def _observation_space(kind_size: int) -> spaces.Box:
    if kind_size == 1:
        return spaces.Box(low=0.0, high=1000.0, shape=(1,), dtype=np.float32)
    return spaces.Box(low=-np.inf, high=np.inf, shape=(kind_size,), dtype=np.float32)


def _sim_json(sim: dict | None) -> str | None:
    """``sim`` (settings over the preset, laid out as a sim config's TOML) for the native side."""
    if sim is None:
        return None
    if not isinstance(sim, dict):
        raise ValueError(f"sim must be a dict of simulation settings, e.g. {{'sensor': {{'noise': False}}}}, not {type(sim).__name__}")
    return json.dumps(sim)


def _dose(action: Any, high: float) -> float:
    """The dose of a Box action: float32 rounding at the bound clipped, anything else kept
    (the simulator's fail-safe judges it)."""
    a = float(np.asarray(action, dtype=np.float64).reshape(-1)[0])
    if high < a <= high * (1.0 + 1e-6):
        return high
    return a


def _start(env, seed: int | None, episode: int = 0):
    """Starts `env`'s simulator on `seed`, or on a draw of the env's own generator (seeded
    by gymnasium's reset) without one, at `episode` of that seed's run (one environment
    only); returns the first observation."""
    if seed is None:
        seed = int(env.np_random.integers(_SEED_RANGE))
    env._started = True
    if episode:
        return env._sim.reset(int(seed) % _SEED_RANGE, episode)
    return env._sim.reset(int(seed) % _SEED_RANGE)


def _episode_option(options: dict | None) -> int:
    """`options["episode"]` (0 without it): which episode of the seed's run to start."""
    options = options or {}
    unknown = sorted(set(options) - {"episode"})
    if unknown:
        raise ValueError(f"unknown reset options {unknown}: the only option is 'episode' (an integer >= 0)")
    episode = options.get("episode", 0)
    if isinstance(episode, bool) or not isinstance(episode, (int, np.integer)) or not 0 <= episode < 2**32:
        raise ValueError(f"options['episode'] = {episode!r}: an integer >= 0 (trainer evaluate's episode index)")
    return int(episode)


def _check_started(env) -> None:
    if not env._started:
        raise gym.error.ResetNeeded("call reset() before step()")


class T1DEnv(gym.Env):
    """One virtual patient (``patient``: a simglucose name such as ``"adult#003"``)."""

    metadata = {"render_modes": []}

    def __init__(
        self,
        patient: str = "adult#003",
        preset: str = "paper",
        observation: str = "features",
        reward: str = "magni",
        episode_days: int | None = None,
        cgm_noise: bool | None = None,
        sim: dict | None = None,
    ) -> None:
        self._sim = _native.Simulator(
            patient,
            preset=preset,
            sim=_sim_json(sim),
            episode_days=episode_days,
            cgm_noise=cgm_noise,
            observation=observation,
            reward=reward,
        )
        self.action_space = spaces.Box(low=0.0, high=np.float32(self._sim.action_max), shape=(1,), dtype=np.float32)
        self.observation_space = _observation_space(self._sim.observation_size)
        self.patient = self._sim.patient
        self.basal_u_per_min = self._sim.basal
        self.episode_steps = self._sim.episode_steps
        self._started = False

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Starts an episode; with ``options={"episode": k}`` the k-th episode of ``seed``'s
        run, which on the same sim config is `trainer evaluate`'s episode k on evaluation
        seed ``seed`` (its reports print the seed)."""
        episode = _episode_option(options)
        super().reset(seed=seed)
        return _start(self, seed, episode), {}

    def step(self, action):
        _check_started(self)
        return self._sim.step(_dose(action, self._sim.action_max))


class T1DVectorEnv(VectorEnv):
    """Many virtual patients (``patients``, one environment each; a patient may repeat),
    stepped in Rust in parallel. Observations have shape (num_envs, observation size)."""

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        patients: list[str] | None = None,
        num_envs: int | None = None,
        preset: str = "paper",
        observation: str = "features",
        reward: str = "magni",
        episode_days: int | None = None,
        cgm_noise: bool | None = None,
        patient: str | None = None,
        sim: dict | None = None,
    ) -> None:
        if patients is None:
            patients = [patient or "adult#003"] * (num_envs or 1)
        elif num_envs is not None and num_envs != len(patients):
            raise ValueError(f"num_envs = {num_envs} but {len(patients)} patients; give one or the other")
        self._sim = _native.VecSimulator(
            list(patients),
            preset=preset,
            sim=_sim_json(sim),
            episode_days=episode_days,
            cgm_noise=cgm_noise,
            observation=observation,
            reward=reward,
        )
        self.num_envs = self._sim.num_envs
        self.patients = self._sim.patients
        high = np.asarray(self._sim.action_max, dtype=np.float64)
        self._high = high
        self.single_observation_space = _observation_space(self._sim.observation_size)
        # one action space for every environment: the smallest maximum (a larger dose for a
        # patient whose maximum is higher can still be passed; the fail-safe judges it)
        self.single_action_space = spaces.Box(low=0.0, high=np.float32(high.min()), shape=(1,), dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.episode_steps = self._sim.episode_steps
        self._started = False

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        if isinstance(seed, (list, tuple)):
            raise ValueError("seed must be one integer (environment i is seeded by seed + i) or None")
        super().reset(seed=seed)
        return _start(self, seed), {}

    def step(self, actions):
        _check_started(self)
        doses = np.asarray(actions, dtype=np.float64).reshape(self.num_envs, -1)[:, 0].copy()
        near = (doses > self._high) & (doses <= self._high * (1.0 + 1e-6))
        doses[near] = self._high[near]
        return self._sim.step(doses)
