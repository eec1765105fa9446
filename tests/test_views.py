"""The run-loading command line of rendering and recording (``python -m training.views``)."""

from __future__ import annotations

import pytest

from training.views import main


def test_record_writes_a_recording_of_a_demo_policy(tmp_path, capsys):
    out = tmp_path / "demo.rrd"
    assert main(["record", "--demo-policy", "constant", "--variant", "NC", "--seed", "1",
                 "--rollouts", "2", "--rrd", str(out)]) == 0
    assert out.is_file() and out.stat().st_size > 0
    assert "wrote 2 rollout(s)" in capsys.readouterr().out


def test_bad_arguments_are_refused_with_the_option_named(tmp_path):
    with pytest.raises(SystemExit, match="--data and --pair go together"):
        main(["record", "--demo-policy", "constant", "--data", str(tmp_path / "x.csv"),
              "--rrd", str(tmp_path / "o.rrd")])
    with pytest.raises(SystemExit, match="--run .*not a directory"):
        main(["record", "--run", str(tmp_path / "missing"), "--rrd", str(tmp_path / "o.rrd")])
    with pytest.raises(SystemExit):  # argparse: unknown view
        main(["render", "--demo-policy", "random", "--views", "side", "--out", str(tmp_path / "o.mp4")])
