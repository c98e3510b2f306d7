"""The reading confidence: each uncertain region's top weight, recalibrated by a fitted logistic map."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import eos_pomdp as eos
from eos_pomdp import belief as B
from eos_pomdp.belief.reading_confidence import (ReadingCalibration, fit_reading_calibration, shipped,
                                                 top_reading_weight)
from eos_pomdp.cli.main import main
from eos_pomdp.errors import CheckpointError, InputError


def test_the_top_weight_of_each_uncertain_region_and_nan_elsewhere(two_boxes):
    # region 0: h0 = o1 (w 0.4), h1 = o2 + o3 (w 0.6); the other region slots are invalid
    top = np.asarray(top_reading_weight(two_boxes))
    assert top[0] == pytest.approx(0.6, abs=1e-6) and np.isnan(top[1:]).all()
    batch = B.stack_beliefs([two_boxes.without_images()] * 2)
    both = np.asarray(jax.vmap(eos.reading_confidence)(batch))
    np.testing.assert_allclose(both[:, 0], float(shipped()(0.6)), rtol=1e-6)


def test_the_map_is_monotone_and_the_identity_changes_nothing():
    p = np.linspace(0.01, 0.99, 50)
    np.testing.assert_allclose(ReadingCalibration()(p), p, atol=1e-6)
    q = np.asarray(ReadingCalibration(0.5, 0.3)(p))
    assert (np.diff(q) > 0).all() and q[0] > p[0] and q[-1] < p[-1]


def test_the_fit_recovers_an_overconfident_source():
    """Hits drawn with probability σ(0.5·logit(p) + 0.2): the fit finds that slope and offset and scores better."""
    rng = np.random.default_rng(0)
    p = rng.uniform(0.3, 0.999, 20000)
    truth = ReadingCalibration(0.5, 0.2)
    hit = rng.random(p.size) < np.asarray(truth(p))
    for score in ("brier", "log"):
        fitted, info = fit_reading_calibration(p, hit, score)
        assert fitted.slope == pytest.approx(0.5, abs=0.05) and fitted.offset == pytest.approx(0.2, abs=0.08)
        assert info["pairs"] == p.size and info["score"] == score and info["after"] < info["before"]
    with pytest.raises(InputError):
        fit_reading_calibration([1.2], [1])
    with pytest.raises(InputError, match="brier"):
        fit_reading_calibration(p, hit, "accuracy")


def test_each_fit_is_best_by_its_own_score():
    """On pairs the map cannot make exact (hits that depend on more than the weight), the Brier fit has the lower
    Brier score and the log fit the lower log score."""
    rng = np.random.default_rng(1)
    p = rng.uniform(0.3, 0.999, 5000)
    hit = rng.random(p.size) < np.where(p > 0.9, 0.97, 0.5 + 0.3 * np.sin(9 * p) ** 2)
    maps = {score: fit_reading_calibration(p, hit, score)[0] for score in ("brier", "log")}
    q = {score: np.clip(np.asarray(m(p), float), 1e-6, 1 - 1e-6) for score, m in maps.items()}
    brier = {score: np.mean((v - hit) ** 2) for score, v in q.items()}
    log = {score: -np.mean(np.where(hit, np.log(v), np.log1p(-v))) for score, v in q.items()}
    assert brier["brier"] < brier["log"] and log["log"] < log["brier"]


def test_a_missing_or_bad_calibration_file_names_the_path(tmp_path):
    with pytest.raises(CheckpointError, match="nope.json"):
        ReadingCalibration.read(tmp_path / "nope.json")
    for name, text in (("torn.json", '{"version": 1, "calib'), ("old.json", '{"version": 0, "calibration": '
                                                                           '{"slope": 1, "offset": 0}}'),
                       ("flat.json", '{"version": 1, "calibration": {"slope": 0, "offset": 0}}')):
        (tmp_path / name).write_text(text)
        with pytest.raises(CheckpointError, match=name):
            ReadingCalibration.read(tmp_path / name)


def _rows(path, pairs, **run_line):
    run = {"run": {"benchmark": "embodied", "seed": 1400000} | run_line}
    rows = [{"scene": i, "methods": {"eos": {"F_n": [0.5], "calibration": {"step": [0] * len(p), "p": p,
                                                                             "hit": h}}}}
            for i, (p, h) in enumerate(pairs)]
    path.write_text("\n".join(json.dumps(r) for r in [run] + rows) + "\n")
    return path


def test_fit_calibration_writes_a_file_the_belief_reads(tmp_path, capsys):
    rng = np.random.default_rng(1)
    pairs = []
    for _ in range(30):
        p = rng.uniform(0.5, 0.99, 20)
        pairs.append((p.tolist(), (rng.random(20) < 0.7).tolist()))
    runs = _rows(tmp_path / "fit.jsonl", pairs)
    out = tmp_path / "cal.json"
    assert main(["fit", "calibration", "--runs", str(runs), "--methods", "eos,random", "--out", str(out),
                 "--check", str(runs)]) == 0
    fitted = ReadingCalibration.read(out)
    content = json.loads(out.read_text())
    assert content["fitted_on"]["pairs"] == 600 and content["fitted_on"]["scenes"] == [[1400000, i] for i in range(30)]
    assert content["score"] == "brier" and content["after"] <= content["before"]
    assert content["fitted_on"]["segmenter"] == "net"  # the run line names none: the default's
    held_out = content["held_out"]
    assert held_out["pairs"] == 600 and held_out["by_method"]["eos"]["pairs"] == 600
    assert held_out["by_method"]["random"] is None  # these runs hold eos's pairs only
    assert fitted.slope > 0 and float(fitted(0.99)) < 0.9  # hits at 0.7 whatever the weight
    assert main(["fit", "calibration", "--episodes", str(tmp_path), "--out", str(tmp_path / "x.json")]) != 0
    assert not (tmp_path / "x.json").exists()
    assert jnp.isfinite(shipped()(0.5))


def test_each_segmenter_has_its_own_shipped_map_and_another_gets_a_typed_error():
    from eos_pomdp.belief.reading_confidence import FITTED_BY_SEGMENTER

    maps = {name: shipped(name) for name in FITTED_BY_SEGMENTER}
    assert maps["net"] == shipped() and maps["embedded"] != maps["net"]
    for name, path in FITTED_BY_SEGMENTER.items():
        assert json.loads(path.read_text())["fitted_on"]["segmenter"] == name
    with pytest.raises(InputError, match="'sam'"):
        shipped("sam")


def test_a_calibration_is_fitted_on_runs_of_one_segmenter(tmp_path):
    pairs = [([0.9, 0.6], [True, False])] * 3
    net, embedded = _rows(tmp_path / "a.jsonl", pairs), _rows(tmp_path / "b.jsonl", pairs, segmenter="embedded")
    out = tmp_path / "cal.json"
    assert main(["fit", "calibration", "--runs", str(net), str(embedded), "--out", str(out)]) != 0
    assert not out.exists()
    assert main(["fit", "calibration", "--runs", str(embedded), "--out", str(out)]) == 0
    assert json.loads(out.read_text())["fitted_on"]["segmenter"] == "embedded"
