"""A checkpoint's actor from Python, and its networks as safetensors in torch's layout (issue 41).

The checkpoints come from ``python/tests/pytest.rs`` (``cargo test -p paint-py``), written by
the controller's own save: a π_priori with critics (``prior/``) and a slider on it
(``slider/``, safe to λ = 2, saved at 1.5), on the state statistics of ``data/``.
"""

import json
import os
from pathlib import Path

import numpy as np
import pytest
from safetensors.numpy import load_file

import paint_rs

FIXTURES = os.environ.get("PAINT_TEST_FIXTURES")
pytestmark = pytest.mark.skipif(not FIXTURES, reason="the checkpoints are written by python/tests/pytest.rs: run cargo test -p paint-py")


def fixture(name):
    return Path(FIXTURES) / name


def states():
    return paint_rs.load_dataset(fixture("data"))["observations"]


def sequential(tensors, prefix=""):
    """nn.Sequential(Linear, ReLU, …, Linear) from its state dict, in float32 as torch runs it."""
    layers = []
    while f"{prefix}{2 * len(layers)}.weight" in tensors:
        k = 2 * len(layers)
        layers.append((tensors[f"{prefix}{k}.weight"], tensors[f"{prefix}{k}.bias"]))

    def forward(x):
        x = x.astype(np.float32)
        for i, (w, b) in enumerate(layers):
            x = x @ w.T + b
            if i + 1 < len(layers):
                x = np.maximum(x, 0.0)
        return x[:, 0]

    return forward


def normalised(meta, s):
    mean = np.array(meta["normalization"]["mean"], dtype=np.float32)
    std = np.array(meta["normalization"]["std"], dtype=np.float32)
    return (s.astype(np.float32) - mean) / np.where(std > 0, std, 1.0).astype(np.float32)


def dose(meta, a):
    lo, hi = meta["action"]["min_u_per_min"], meta["action"]["max_u_per_min"]
    return lo + (a.astype(np.float64) + 1.0) * 0.5 * (hi - lo)


def test_the_actor_rebuilt_from_safetensors_gives_the_controllers_doses():
    policy = paint_rs.Policy(fixture("prior"))
    meta = json.loads(policy.checkpoint_json)
    s = states()
    served = policy(s)
    actor = sequential(load_file(fixture("prior") / "actor.safetensors"))
    rebuilt = dose(meta, np.tanh(actor(normalised(meta, s))))
    assert served.shape == (len(s),) and served.dtype == np.float64
    lo, hi = policy.action_range
    assert np.all((served >= lo) & (served <= hi))
    assert np.std(served) > 1e-3 * hi, "the doses vary with the state (the comparison can fail)"
    assert np.max(np.abs(served - rebuilt)) <= 1e-6
    assert policy(s[3]) == served[3], "one state gives one dose"
    assert policy.kind == "prior" and policy.patient == "adult#003" and policy.lambda_ is None


def test_both_critics_load_under_q1_and_q2_with_what_they_read():
    tensors = load_file(fixture("prior") / "critic.safetensors")
    for q in ("q1", "q2"):
        assert tensors[f"{q}.0.weight"].shape == (64, paint_rs.N_FEATURES + 1)
        assert tensors[f"{q}.4.weight"].shape == (1, 64) and tensors[f"{q}.4.bias"].shape == (1,)
    assert not np.array_equal(tensors["q1.0.weight"], tensors["q2.0.weight"])
    from safetensors import safe_open

    with safe_open(fixture("prior") / "critic.safetensors", framework="numpy") as f:
        about = f.metadata()
    meta = json.loads((fixture("prior") / "checkpoint.json").read_text())
    assert json.loads(about["normalization"]) == pytest.approx(meta["normalization"])
    assert "normalised action" in about["input"] and about["network"] == "critic"


def test_the_slider_rebuilt_from_its_two_actors_gives_the_controllers_doses():
    policy = paint_rs.Policy(fixture("slider"))
    meta = json.loads(policy.checkpoint_json)
    slider = meta["slider"]
    s = states()
    x = normalised(meta, s)
    prior = np.tanh(sequential(load_file(fixture("slider") / "prior_actor.safetensors"))(x))
    actor = sequential(load_file(fixture("slider") / "actor.safetensors"))
    for lam in (1.5, 2.0, 0.0):
        policy.lambda_ = lam
        t = np.tanh(actor(np.hstack([x, np.full((len(x), 1), lam / slider["lambda_max"], dtype=np.float32)])))
        a = prior + np.float32(slider["radius_per_lambda"] * lam) * t
        cgm, mean30 = s[:, 0].astype(np.float64), s[:, 1].astype(np.float64)
        ahead = cgm + 30.0 * (cgm - mean30) / 16.5
        guarded = (cgm < slider["low_guard_mg_dl"]) | (ahead < slider["low_guard_mg_dl"])
        a = np.where(guarded & (a > prior), prior, np.clip(a, -1.0, 1.0)) if lam > 0 else prior
        assert np.max(np.abs(policy(s) - dose(meta, a))) <= 1e-6, f"λ = {lam}"
    policy.lambda_ = 2.0
    assert np.max(np.abs(policy(s) - dose(meta, prior))) > 1e-4, "λ moves the slider off π_priori"
    with pytest.raises(ValueError, match="safe range"):
        policy.lambda_ = 2.5
    assert policy.lambda_ == 2.0, "a refused λ leaves the served one"
    assert paint_rs.Policy(fixture("slider"), lambda_=0.5).lambda_ == 0.5
    assert policy.safe_lambda_max == 2.0


def test_bad_checkpoints_and_bad_states_are_clear_python_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="not a checkpoint folder"):
        paint_rs.Policy(tmp_path)
    with pytest.raises(ValueError, match="safe range"):
        paint_rs.Policy(fixture("slider"), lambda_=3.0)
    with pytest.raises(ValueError, match="without a slider"):
        paint_rs.Policy(fixture("prior"), lambda_=1.0)
    policy = paint_rs.Policy(fixture("prior"))
    s = states()[:4].copy()
    s[2, 5] = np.nan
    with pytest.raises(ValueError, match="row 2 feature 5"):
        policy(s)
    with pytest.raises(ValueError, match="expected"):
        policy(np.zeros((3, 20)))
    damaged = tmp_path / "damaged"
    damaged.mkdir()
    for f in (fixture("prior")).iterdir():
        (damaged / f.name).write_bytes(f.read_bytes())
    (damaged / "actor.bin").write_bytes(b"\0" * 12)
    with pytest.raises(ValueError, match="actor.bin"):
        paint_rs.Policy(damaged)


def test_torch_loads_the_actor_in_one_line():
    if os.environ.get("PAINT_TORCH_TESTS") == "require":
        import torch  # CI installs it: a missing torch fails here, never skips
    else:
        torch = pytest.importorskip(
            "torch", reason="torch is not installed (PAINT_TORCH_TESTS=require installs it; the numpy rebuild above checks the same layout)"
        )
    from safetensors.torch import load_file as load_torch

    meta = json.loads((fixture("prior") / "checkpoint.json").read_text())
    shapes = meta["actor_layers"]
    modules = []
    for i, (n_in, n_out) in enumerate(shapes):
        modules.append(torch.nn.Linear(n_in, n_out))
        if i + 1 < len(shapes):
            modules.append(torch.nn.ReLU())
    actor = torch.nn.Sequential(*modules)
    actor.load_state_dict(load_torch(fixture("prior") / "actor.safetensors"))
    s = states()
    with torch.no_grad():
        a = torch.tanh(actor(torch.from_numpy(normalised(meta, s)))).numpy()[:, 0]
    assert np.max(np.abs(paint_rs.Policy(fixture("prior"))(s) - dose(meta, a))) <= 1e-6
