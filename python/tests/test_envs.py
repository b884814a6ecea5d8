"""The gymnasium door (issue 41): environments, seeds, bad arguments, datasets."""

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import paint_rs
from paint_rs import T1DEnv, T1DVectorEnv


@pytest.mark.parametrize("observation", ["features", "cgm"])
@pytest.mark.parametrize("reward", ["magni", "risk_diff"])
def test_gymnasiums_own_checker_passes(observation, reward):
    check_env(T1DEnv(observation=observation, reward=reward, episode_days=1), skip_render_check=True)


def test_registered_id_makes_the_env_and_the_vector_env():
    env = gym.make("paint/T1D-v0", patient="child#004", observation="cgm")
    obs, _ = env.reset(seed=3)
    assert obs.shape == (1,) and 39.0 <= obs[0] <= 400.0
    envs = gym.make_vec("paint/T1D-v0", num_envs=3, vectorization_mode="vector_entry_point", patient="adult#003")
    obs, _ = envs.reset(seed=3)
    assert obs.shape == (3, paint_rs.N_FEATURES)


def rollout(env, seed, steps, dose, options=None):
    obs, _ = env.reset(seed=seed, options=options)
    out = [obs]
    for _ in range(steps):
        obs, reward, terminated, truncated, info = env.step(np.array([dose], dtype=np.float32))
        out.append(np.append(obs, reward))
        assert not terminated and not truncated
    return np.concatenate(out)


def test_a_reset_seed_reproduces_the_episode_and_another_seed_differs():
    env = T1DEnv(patient="adolescent#006")
    a = rollout(env, 11, 200, 0.015)
    b = rollout(T1DEnv(patient="adolescent#006"), 11, 200, 0.015)
    c = rollout(env, 12, 200, 0.015)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_a_reset_episode_option_starts_that_episode_of_the_seeds_run():
    env = T1DEnv(patient="adolescent#006")
    first = rollout(env, 11, 200, 0.015)
    assert np.array_equal(first, rollout(env, 11, 200, 0.015, {"episode": 0})), "episode 0 is the plain reset"
    third = rollout(env, 11, 200, 0.015, {"episode": 3})
    assert np.array_equal(third, rollout(T1DEnv(patient="adolescent#006"), 11, 200, 0.015, {"episode": 3}))
    assert not np.array_equal(third, first), "another episode, other meals and noise"
    for bad in ({"episode": -1}, {"episode": 1.5}, {"episode": True}, {"epsiode": 2}):
        with pytest.raises(ValueError):
            env.reset(seed=11, options=bad)


def test_episodes_end_as_in_the_datasets():
    env = T1DEnv(episode_days=1)
    env.reset(seed=0)
    for k in range(env.episode_steps):
        _, _, terminated, truncated, _ = env.step(np.array([env.basal_u_per_min], dtype=np.float32))
        assert not terminated
        assert truncated == (k == env.episode_steps - 1)
    with pytest.raises(ValueError, match="call reset"):
        env.step(np.array([0.01], dtype=np.float32))
    # a large overdose drives the true BG below 10 mg/dL: terminated, not truncated
    env.reset(seed=0)
    for _ in range(env.episode_steps):
        _, _, terminated, truncated, info = env.step(env.action_space.high)
        if terminated:
            assert not truncated and info["bg_mg_dl"] < 10.0
            break
    else:
        pytest.fail("nine times the basal for a day did not end the episode")


def test_bad_arguments_are_clear_python_errors_and_bad_doses_fall_back_to_the_basal():
    for kwargs, words in [
        ({"patient": "adult#099"}, "adult#099"),
        ({"observation": "image"}, "observation 'image'"),
        ({"reward": "tir"}, "reward 'tir'"),
        ({"preset": "fast"}, "fast"),
        ({"episode_days": 0}, "episode_days"),
    ]:
        with pytest.raises(ValueError, match=words):
            T1DEnv(**kwargs)
    env = T1DEnv()
    with pytest.raises(gym.error.ResetNeeded):
        env.step(np.array([0.01], dtype=np.float32))
    env.reset(seed=1)
    for bad in [math.nan, -0.01, 10.0]:
        _, _, _, _, info = env.step(np.array([bad]))
        assert info["dose_fallback"], bad
    _, _, _, _, info = env.step(np.array([0.01]))
    assert not info["dose_fallback"]
    with pytest.raises(ValueError, match="one dose"):
        T1DVectorEnv(patients=["adult#003", "child#004"])._sim.step(np.zeros(3))


def test_the_vector_env_steps_each_patient_as_the_single_env_does():
    patients = ["adult#003", "child#004", "adolescent#006"]
    envs = T1DVectorEnv(patients=patients)
    obs, _ = envs.reset(seed=5)
    singles = [T1DEnv(patient=p) for p in patients]
    single_obs = [e.reset(seed=5 + i)[0] for i, e in enumerate(singles)]
    assert np.array_equal(obs, np.stack(single_obs))
    doses = np.array([[0.02], [0.005], [0.012]], dtype=np.float32)
    for _ in range(100):
        obs, rewards, terminated, truncated, info = envs.step(doses)
        for i, e in enumerate(singles):
            o, r, t, tr, _ = e.step(doses[i])
            assert np.array_equal(obs[i], o) and rewards[i] == r and terminated[i] == t and truncated[i] == tr


def test_the_vector_env_resets_an_ended_episode_on_the_next_step():
    envs = T1DVectorEnv(num_envs=2, episode_days=1)
    envs.reset(seed=0)
    doses = np.full((2, 1), 0.01, dtype=np.float32)
    for _ in range(envs.episode_steps - 1):
        _, _, _, truncated, info = envs.step(doses)
        assert not truncated.any() and not info["autoreset"].any()
    _, _, _, truncated, _ = envs.step(doses)
    assert truncated.all()
    obs, rewards, terminated, truncated, info = envs.step(doses)
    assert info["autoreset"].all() and not truncated.any() and not terminated.any() and (rewards == 0).all()
    # the new episode starts from the steady state: its first features pad with the first reading
    assert (obs[:, 0] == obs[:, 1]).all()
    _, _, _, _, info = envs.step(doses)
    assert not info["autoreset"].any()


def test_a_generated_dataset_loads_as_arrays(tmp_path):
    out = tmp_path / "data"
    paint_rs.generate_dataset(str(out), ["adult#003"], 600, seed=0)
    d = paint_rs.load_dataset(out)
    n = 600
    assert d["observations"].shape == (n, paint_rs.N_FEATURES) and d["observations"].dtype == np.float32
    assert d["actions"].shape == (n, 1) and d["rewards"].shape == (n,)
    assert d["metadata"]["patient"]["patient"] == "adult#003"
    ends = d["terminals"] | d["timeouts"]
    within = ~ends[:-1]
    assert np.array_equal(d["next_observations"][:-1][within], d["observations"][1:][within])
    assert ends[-1], "the last transition ends its episode"
    assert (d["actions"] >= 0).all() and (d["actions"] <= d["metadata"]["patient"]["action_max_u_per_min"]).all()
    with pytest.raises(ValueError, match="no data for patient 'child#004'"):
        paint_rs.load_dataset(out, patient="child#004")
    with pytest.raises(FileNotFoundError, match="not a dataset folder"):
        paint_rs.load_dataset(tmp_path)
    with pytest.raises(ValueError, match="already holds a dataset"):
        paint_rs.generate_dataset(str(out), ["adult#003"], 10)
