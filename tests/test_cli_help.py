"""Every command's ``--help`` prints and exits 0 (argparse formats help text with ``%``, so a
docstring saying "10% margins" turned into a crash of ``python -m training.sac --help``)."""

from __future__ import annotations

import contextlib
import importlib
import io

import pytest

COMMANDS = ["pedmujoco.demo", "training.bc.pipeline", "training.demo", "training.export",
            "training.sac.run", "training.views", "fitting.bc_eval", "fitting.demo_replay",
            "fitting.evaluate", "fitting.fit", "fitting.study.run", "fitting.study.publish",
            "data.extract", "data.plot"]


@pytest.mark.parametrize("module", COMMANDS)
def test_help_prints_and_exits_zero(module: str) -> None:
    main = importlib.import_module(module).main
    out = io.StringIO()
    with contextlib.redirect_stdout(out), pytest.raises(SystemExit) as e:
        main(["--help"])
    assert e.value.code == 0
    assert "usage:" in out.getvalue()


def test_training_help_keeps_a_percent_sign_of_a_docstring() -> None:
    from training.settings.config import build_parser
    assert "10% margins" in build_parser().format_help()
