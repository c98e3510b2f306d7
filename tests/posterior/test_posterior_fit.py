"""The observation model fitted by maximum likelihood on recorded pushes (synthetic records with a known answer)."""

import json

import numpy as np
import pytest

from eos_pomdp.errors import CheckpointError, ConfigError, InputError
from eos_pomdp.posterior.fit import evaluate, fit_likelihood, fit_update, load_fit, load_pushes
from eos_pomdp.tracking import LikelihoodConfig


def _write_pushes(folder, n=12, seed=0, noise=0.004, bias=0.0):
    """``n`` pushes of 3 hypotheses in 4 worlds: the right hypothesis' worlds predict the observed depth up to
    sensor noise ``noise`` (m); the others are off by 2–6 cm over a patch, except in every fourth push, where the
    world model is wrong and a wrong hypothesis predicts best. The prior favours a wrong one by ``bias`` nats."""
    rng = np.random.default_rng(seed)
    folder.mkdir(parents=True, exist_ok=True)
    for i in range(n):
        truth = np.full((12, 16), 0.8, np.float32)
        truth[3:9, 4:12] -= rng.uniform(0.03, 0.08)
        observed = truth + rng.normal(0, noise, truth.shape).astype(np.float32)
        right = int(rng.integers(3))
        reading = np.array([0, 1, 2, right], np.int64)
        predicted = np.repeat(truth[None], 4, axis=0)
        best = right if i % 4 else (right + 2) % 3
        for w, h in enumerate(reading):
            if h != best:
                predicted[w, 2:7, 3:9] += rng.uniform(0.02, 0.06)
        closeness = np.where(np.arange(3) == right, 0.9, 0.5)
        prior = np.where(np.arange(3) == (right + 1) % 3, bias, 0.0)
        np.savez_compressed(folder / f"episode{1000 + i}_t0.npz", observed=observed, predicted=predicted,
                            world_reading=reading, prior=prior, rigidity=np.array([0.0, np.inf, -np.inf]),
                            closeness=closeness, weight_coef=np.float64(1.0))


def test_the_fit_lowers_the_log_score_and_keeps_what_identifies(tmp_path):
    _write_pushes(tmp_path / "fit", bias=1.0)
    pushes = load_pushes(tmp_path / "fit")
    assert len(pushes) == 12 and pushes.predicted.shape == (12, 4, 12, 16) and pushes.valid.all()
    assert (pushes.closest.sum(axis=1) == 1).all() and pushes.episodes[0] == 1000
    start = LikelihoodConfig(sigma=0.001, temperature=1.0)  # overconfident: one wrong pixel decides
    before = evaluate(pushes, start)
    fitted = fit_likelihood(pushes, start, steps=150, lr=0.1)
    after = evaluate(pushes, fitted)
    assert before["identification"] == pytest.approx(0.75) and before["log_score"] > 10  # sure, and wrong a quarter
    assert after["log_score"] < before["log_score"] - 5 and after["log_score"] < np.log(3)  # better than chance
    assert after["identification"] >= 0.6 and after["chance"] == pytest.approx(1 / 3)
    # held-out pushes of the same kind: what was fitted carries
    _write_pushes(tmp_path / "dev", seed=1, bias=1.0)
    dev = load_pushes(tmp_path / "dev")
    assert evaluate(dev, fitted)["log_score"] < evaluate(dev, start)["log_score"]
    # the fit is deterministic
    assert fit_likelihood(pushes, start, steps=150, lr=0.1) == fitted


def test_both_ranks_on_rigidity_and_reads_its_infinities_as_decided(tmp_path):
    _write_pushes(tmp_path / "fit", n=3)
    pushes = load_pushes(tmp_path / "fit", "both")
    assert pushes.base[0, 1] == 1e3 and pushes.base[0, 2] == -1e3
    with pytest.raises(ConfigError):
        load_pushes(tmp_path / "fit", "rigid")


def test_the_file_round_trips_with_the_seeds_used_and_bad_files_say_what_is_wrong(tmp_path):
    from eos_pomdp.cli.main import main

    _write_pushes(tmp_path / "fit", n=4)
    out = tmp_path / "fit.json"
    assert main(["fit", "update", "--episodes", str(tmp_path / "fit"), "--out", str(out), "--steps", "20"]) == 0
    content = json.loads(out.read_text())
    assert content["fitted_on"] == {"pushes": 4, "episode_seeds": [1000, 1001, 1002, 1003]}
    assert content["after"]["log_score"] <= content["before"]["log_score"]
    assert load_fit(out) == LikelihoodConfig(**content["likelihood"])
    assert fit_update(tmp_path / "fit", steps=20)["likelihood"] == content["likelihood"]
    with pytest.raises(CheckpointError, match="no fitted"):
        load_fit(tmp_path / "missing.json")
    (tmp_path / "bad.json").write_text(json.dumps(content | {"version": 99}))
    with pytest.raises(CheckpointError, match="version"):
        load_fit(tmp_path / "bad.json")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(CheckpointError, match="not a fitted"):
        load_fit(tmp_path / "bad.json")


def test_missing_or_foreign_records_are_typed_errors(tmp_path):
    with pytest.raises(InputError, match="not a folder"):
        load_pushes(tmp_path / "none")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="no recorded pushes"):
        load_pushes(tmp_path / "empty")
    np.savez(tmp_path / "empty" / "x.npz", observed=np.zeros((2, 2)))
    with pytest.raises(InputError, match="lacks"):
        load_pushes(tmp_path / "empty")
    (tmp_path / "empty" / "x.npz").write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(InputError, match="not a recorded push"):
        load_pushes(tmp_path / "empty")
