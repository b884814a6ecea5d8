"""A PAINT dataset as a Minari dataset (issue 41): the same transitions, episodes as gymnasium ends them."""

import minari
import numpy as np

import paint_rs


def test_a_dataset_exports_to_minari_and_loads_back_unchanged(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    out = tmp_path / "data"
    # 10-day episodes of 4,800 steps: one whole episode, then one cut by the dataset's end
    paint_rs.generate_dataset(str(out), ["adult#003"], 6000, seed=1)
    d = paint_rs.load_dataset(out)
    paint_rs.to_minari(out, "paint/adult003-test-v0", author="pytest")
    back = minari.load_dataset("paint/adult003-test-v0")
    assert back.total_episodes == 2 and back.total_steps == 6000
    eps = list(back.iterate_episodes())
    assert [len(e.actions) for e in eps] == [4800, 1200]
    assert np.array_equal(np.concatenate([e.observations[:-1] for e in eps]), d["observations"])
    assert np.array_equal(np.concatenate([e.observations[1:] for e in eps]), d["next_observations"])
    assert np.array_equal(np.concatenate([e.actions for e in eps]), d["actions"])
    assert np.allclose(np.concatenate([e.rewards for e in eps]), d["rewards"], rtol=0, atol=0)
    assert eps[0].truncations[-1] and not eps[0].truncations[:-1].any(), "the 10-day episode ends at its length"
    assert eps[1].truncations[-1], "the episode cut by the dataset's end is truncated there"
    assert not any(e.terminations.any() for e in eps)
    assert back.action_space.high[0] == np.float32(d["metadata"]["patient"]["action_max_u_per_min"])
    assert back.observation_space.shape == (paint_rs.N_FEATURES,)


def test_a_gap_in_the_records_breaks_the_episode(tmp_path):
    out = tmp_path / "data"
    paint_rs.generate_dataset(str(out), ["child#004"], 300, seed=2)
    d = paint_rs.load_dataset(out)
    keep = np.r_[0:100, 101:300]
    gapped = {k: (v[keep] if isinstance(v, np.ndarray) else v) for k, v in d.items()}
    eps = paint_rs.episodes(gapped)
    assert [len(rows) for rows, _ in eps] == [100, 199]
    rows, observations = eps[0]
    assert np.array_equal(observations[-1], d["next_observations"][99]), "the segment keeps its own last next state"
    assert len(paint_rs.episodes(d)) == 1
