"""A user without the data (an installed package: no ../shared) is told where to get it."""

from __future__ import annotations

from pathlib import Path

import pytest

from data import extract
from data.readers import cqut_read, dut_read
from data.readers.sources import CQUT, DUT


@pytest.mark.parametrize("reader, source", [(dut_read, DUT), (cqut_read, CQUT)])
def test_missing_default_folder_says_where_the_data_comes_from(
        reader, source, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:  # type: ignore[no-untyped-def]
    monkeypatch.delenv(reader.ENV_VAR, raising=False)
    monkeypatch.setattr(reader, "DEFAULT_ROOT", tmp_path / "no-shared" / "data")
    with pytest.raises(FileNotFoundError) as e:
        reader.resolve_root()
    msg = str(e.value)
    for needed in (str(tmp_path / "no-shared"), "default folder", source.url, source.commit,
                   f"--root CLONE/{source.folder}", source.env_var, "cite"):
        assert needed in msg, needed


@pytest.mark.parametrize("reader, source", [(dut_read, DUT), (cqut_read, CQUT)])
def test_env_var_pointing_nowhere_names_it_and_the_source(
        reader, source, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:  # type: ignore[no-untyped-def]
    nowhere = tmp_path / "nowhere"
    monkeypatch.setenv(reader.ENV_VAR, str(nowhere))
    with pytest.raises(FileNotFoundError) as e:
        reader.resolve_root()
    msg = str(e.value)
    assert msg.startswith(f"{nowhere}: no {source.name} data here")
    assert "folder given" in msg and source.url in msg and source.commit in msg


def test_extract_cli_prints_it(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                               capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.delenv(dut_read.ENV_VAR, raising=False)
    monkeypatch.setattr(dut_read, "DEFAULT_ROOT", tmp_path / "missing")
    assert extract.main(["--source", "dut", "--out", str(tmp_path / "x.csv")]) == 2
    err = capsys.readouterr().err
    assert DUT.url in err and "--root" in err and not (tmp_path / "x.csv").exists()


def test_the_readme_names_both_sources() -> None:
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    for s in (DUT, CQUT):
        assert s.url in readme and s.commit in readme, s.name
