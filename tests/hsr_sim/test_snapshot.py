"""The snapshot CLI writes the start and end images of a seed side by side."""

import cv2
import pytest

from hsr_sim.snapshot import main


def test_snapshot_writes_start_and_end_side_by_side(tmp_path, capsys):
    out = tmp_path / "shots" / "seed0.png"
    assert main(["--seed", "0", "--out", str(out), "--width", "64", "--height", "48"]) == 0
    image = cv2.imread(str(out))
    assert image.shape == (48, 128, 3)
    assert not (image[:, :64] == image[:, 64:]).all()
    assert "seed 0: success" in capsys.readouterr().out


def test_snapshot_refuses_a_non_png_name(tmp_path):
    with pytest.raises(SystemExit) as exit_info:
        main(["--out", str(tmp_path / "seed0.jpg")])
    assert exit_info.value.code == 2
