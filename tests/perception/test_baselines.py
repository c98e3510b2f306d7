"""Baselines of Table I, the segmentation benchmark, the overlay PNG and the segment command."""

import json

import cv2
import numpy as np
import pytest
import synth
from perception_helpers import best_iou

from eos_pomdp.bench.segment import run_bench_segment
from eos_pomdp.bench.segment_image import run_segment
from eos_pomdp.errors import ConfigError, InputError
from eos_pomdp.eval.datasets import DatasetWriter
from eos_pomdp.perception import UncOS
from eos_pomdp.perception.baselines import METHODS, run_methods
from eos_pomdp.viz.segmentation import hypotheses_panel

BOXES = [synth.box(-0.12, 0.0, 0.08, 0.1, 0.1), synth.box(0.1, 0.05, 0.06, 0.06, 0.06, (200, 60, 40))]


def test_every_method_gives_a_label_image():
    rgb, depth, label, K = synth.render(BOXES, 320, 240, noise=0.001)
    out = run_methods(UncOS(), rgb, depth, K, gt_label=label)
    assert tuple(out) == METHODS
    for name, (pred, secs) in out.items():
        assert pred.shape == label.shape and pred.dtype == np.int32 and secs > 0, name
    for name in ("cluster", "topdown", "uncos", "oracle_uncos"):
        pred = out[name][0]
        assert pred.max() == 2, name
        assert all(best_iou(pred == k, label)[1] > 0.8 for k in (1, 2)), name


def test_the_network_alone_reads_as_within_the_full_run():
    """``net`` runs alone from the frame (its own table, foreground and one bandwidth) and gives the label image it
    gives beside every other method."""
    rgb, depth, label, K = synth.render(BOXES, 320, 240, noise=0.001)
    alone = run_methods(UncOS(), rgb, depth, K, methods=["net"])
    assert tuple(alone) == ("net",) and alone["net"][0].max() >= 1
    beside = run_methods(UncOS(), rgb, depth, K, methods=["uncos", "net"])
    assert np.array_equal(alone["net"][0], beside["net"][0]) and tuple(beside) == ("uncos", "net")


def test_methods_are_checked():
    rgb, depth, label, K = synth.render(BOXES, 160, 120)
    with pytest.raises(ConfigError):
        run_methods(UncOS(), rgb, depth, K, methods=["sam"])
    with pytest.raises(InputError):
        run_methods(UncOS(), rgb, depth, K, methods=["oracle_uncos"])


def test_bench_segment_on_a_tiny_dataset(tmp_path):
    rgb, depth, label, K = synth.render(BOXES, 160, 120, noise=0.001)
    with DatasetWriter(tmp_path / "ds", K) as w:
        w.add(rgb, depth, label)
        w.add(rgb[:, ::-1].copy(), depth[:, ::-1].copy(), label[:, ::-1].copy())
    res = run_bench_segment(tmp_path / "ds", methods=["cluster", "uncos"], json_out=tmp_path / "b.json",
                            progress=False)
    assert res["images"] == 2 and set(res["methods"]) == {"cluster", "uncos"}
    row = res["methods"]["uncos"]
    assert set(row) == {"P_n", "R_n", "F_n", "P", "R", "F", "seconds_per_image"}
    assert row["F_n"] > 80 and 0 <= row["P"] <= 100
    assert json.loads((tmp_path / "b.json").read_text())["images"] == 2
    rows = [json.loads(line) for line in (tmp_path / "b.jsonl").read_text().splitlines()][1:]
    assert [r.get("timed_cold", False) for r in rows] == [True, False]  # the first frame carries the compilation
    assert res["median_seconds_per_image"]["uncos"] == rows[1]["methods"]["uncos"]["seconds"]
    sizes = res["whole_by_size"]  # boxes of 6 and 10 cm (their visible points spread wider), each read whole twice
    assert sizes["objects"] == [0, 2, 2, 0, 0] and sizes["methods"]["uncos"] == [None, 100.0, 100.0, None, None]
    assert sizes["frames"] == 2
    assert res["outcomes"] == {"frames": 2, "objects": 4,
                               "methods": {m: {"whole": 4, "merged": 0, "split": 0, "missed": 0, "partial": 0}
                                           for m in ("cluster", "uncos")},
                               "segments": {m: {"object": 4, "fragment": 0, "false": 0} for m in ("cluster", "uncos")}}


def test_bench_segment_records_a_frame_without_objects_as_failed_and_scores_the_rest(tmp_path):
    rgb, depth, label, K = synth.render(BOXES, 160, 120, noise=0.001)
    with DatasetWriter(tmp_path / "ds", K) as w:
        w.add(rgb, depth, label)
        w.add(rgb, depth, np.zeros_like(label))
    res = run_bench_segment(tmp_path / "ds", methods=["cluster"], progress=False)
    assert res["images"] == 1 and res["methods"]["cluster"]["F_n"] > 80
    assert [f["scene"] for f in res["failed"]] == ["000001"] and "holds no object" in res["failed"][0]["error"]


@pytest.mark.parametrize("broken", ["label of another size", "corrupt depth", "depth in millimetres as metres"])
def test_bench_segment_finds_a_broken_dataset_before_it_writes_anything(broken, tmp_path):
    from eos_pomdp.eval.datasets import DatasetError

    rgb, depth, label, K = synth.render(BOXES, 160, 120, noise=0.001)
    with DatasetWriter(tmp_path / "ds", K) as w:
        for _ in range(3):
            w.add(rgb, depth, label)
    if broken == "label of another size":
        cv2.imwrite(str(tmp_path / "ds" / "label" / "000002.png"), np.zeros((60, 80), np.uint8))
    elif broken == "corrupt depth":
        (tmp_path / "ds" / "depth" / "000002.png").write_bytes(b"not a png")
    else:
        camera = json.loads((tmp_path / "ds" / "camera.json").read_text())
        (tmp_path / "ds" / "camera.json").write_text(json.dumps({**camera, "depth_scale": 1.0}))
    with pytest.raises(InputError) as raised:
        run_bench_segment(tmp_path / "ds", methods=["cluster"], json_out=tmp_path / "out" / "b.json", progress=False)
    assert broken == "depth in millimetres as metres" or isinstance(raised.value, DatasetError)
    assert not (tmp_path / "out").exists()


def test_segment_command_writes_overlay_and_summary(tmp_path):
    rgb, depth, _, K = synth.render(BOXES, 320, 240)
    cv2.imwrite(str(tmp_path / "a-color.png"), rgb[:, :, ::-1])
    cv2.imwrite(str(tmp_path / "a-depth.png"), np.round(depth * 1000).astype(np.uint16))
    K.save(tmp_path / "camera.json")
    s = run_segment(tmp_path / "a-color.png", tmp_path / "a-depth.png", tmp_path / "camera.json", tmp_path / "out")
    assert len(s["confident"]) == 2 and s["regions"] == []
    png = cv2.imread(s["files"]["overlay"])
    assert png is not None and png.shape[1] == 320
    assert json.loads(open(s["files"]["summary"]).read())["shape"] == [240, 320]
    with pytest.raises(InputError, match="no such file"):
        run_segment(tmp_path / "missing.png", tmp_path / "a-depth.png", tmp_path / "camera.json", tmp_path)


def test_overlay_shows_each_region_alternative():
    boxes = [synth.box(-0.04, 0.0, 0.08, 0.1, 0.1), synth.box(0.0405, 0.0, 0.08, 0.1, 0.1)]
    rgb, depth, _, K = synth.render(boxes, 320, 240, noise=0.001)
    from eos_pomdp.perception.net import NetSegmenter, NetSegmenterConfig

    seg = NetSegmenter(NetSegmenterConfig(quality=None))  # unfitted scores leave the flush pair in doubt
    res = UncOS(segmenter=seg, topdown=seg.paired_detector())(rgb, depth, K)
    assert res.num_regions >= 1
    img = hypotheses_panel(rgb, res, panel_width=160)
    n_hyp = max(len(r.hypotheses[:3]) for r in res.regions)
    assert img.dtype == np.uint8 and img.shape[1] == 160 * max(1, n_hyp)
    assert img.shape[0] == (1 + min(4, res.num_regions)) * (120 + 18)
