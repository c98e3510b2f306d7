import numpy as np

from eos_pomdp.cli.main import main
from eos_pomdp.eval import open_dataset, segmentation_metrics


def test_sim_dataset_writes_a_readable_dataset(tmp_path, capsys):
    out = tmp_path / "ds"
    assert main(["sim-dataset", "--scenes", "2", "--seed", "7", "--out", str(out),
                 "--width", "160", "--height", "120", "--quiet"]) == 0
    ds = open_dataset(out)
    assert len(ds) == 2 and ds.layout == "project"
    for frame in ds:
        assert frame.rgb.shape == (120, 160, 3) and frame.label is not None
        assert frame.label.max() >= 1 and frame.spec["tags"] is not None
        assert (frame.depth[frame.label > 0] > 0).mean() > 0.5
        assert segmentation_metrics(frame.label, frame.label).F_n == 1.0
    assert '"scenes": 2' in capsys.readouterr().out


def test_cli_errors_are_one_line(tmp_path, capsys):
    out = tmp_path / "ds"
    args = ["sim-dataset", "--scenes", "1", "--out", str(out), "--width", "160", "--height", "120", "--quiet"]
    assert main(args) == 0
    assert main(args) == 2  # the writer refuses a folder that already holds a dataset
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("eos-pomdp sim-dataset: error:")
    assert np.all(np.isfinite(open_dataset(out)[0].depth))
