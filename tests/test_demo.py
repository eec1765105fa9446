"""make demo's videos: one episode of the trained pair, and a real DUT pair against the fitted VMC
(with a tiny stand-in for the committed models/dut/VMC made here)."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest
from conftest import TINIER_TRAIN, pair_meta, synthetic_pair, tiny_settings, write_pairs

import pedmujoco.views.gl as G
from data.canonical.context import KIND_PED, ContextTracks
from data.canonical.load import load_set, make_set, write_set
from fitting import demo_replay
from pedmujoco.humans.params import Population
from pedmujoco.views.render import EpisodeRenderer
from pedmujoco.world.geometry import SiteGeometry
from pedmujoco.world.scene import CONTEXT_RGBA, CrossingScene
from training.demo import DEMO_VIEWS, render_demo_episode
from training.sac.launch import train
from training.settings.config import TrainConfig

TINY = tiny_settings(TINIER_TRAIN, tensorboard=False)


def _needs_gl() -> None:
    try:
        G.make_renderer(CrossingScene().model, 32, 24).close()
    except G.GLUnavailable as e:
        pytest.skip(f"no OpenGL backend on this machine, nothing can be rendered: {e}")


def _synthetic_dut_like(path: Path) -> None:
    rng = np.random.default_rng(0)
    pairs = []
    for k in range(10):  # the start-state KDE needs more pairs than its 5 features
        v, w = rng.uniform(3.0, 6.0), rng.uniform(1.0, 1.6)
        px, py, x0 = rng.uniform(-2.0, 2.0), rng.uniform(-5.0, -3.5), rng.uniform(12.0, 25.0)
        pairs.append(synthetic_pair(f"clip01_p{k}", 21, 0.1, x0, v, 0.0, px, py, w, source="dut",
                                    meta=pair_meta("c1", k, 100 + k)))
    write_pairs(path, pairs, "dut", site=SiteGeometry())


def test_demo_episode_video_has_both_views(tmp_path: Path) -> None:
    _needs_gl()
    run = train(TrainConfig(**TINY, variant="VMC", steps=64), tmp_path / "run")
    out = tmp_path / "demo" / "episode.mp4"
    outcome = render_demo_episode(run, out, seed=0)
    assert outcome and out.is_file()
    frames = iio.imread(out)
    assert frames.shape[0] >= 2 and frames.std() > 1.0  # a moving, non-blank picture
    assert frames.shape[2] == len(DEMO_VIEWS) * G.DEFAULT_WIDTH  # the views side by side


def test_dut_replay_without_models_is_skipped_with_a_message(tmp_path: Path,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    assert demo_replay.main(["--models", str(tmp_path / "models" / "dut" / "VMC"),
                             "--out", str(tmp_path / "x.mp4")]) == 0
    assert "no committed DUT models" in capsys.readouterr().out
    assert not (tmp_path / "x.mp4").exists()


def test_dut_replay_renders_a_real_pair_against_the_fitted_vmc(tmp_path: Path,
                                                              capsys: pytest.CaptureFixture[str]) -> None:
    _needs_gl()
    data = tmp_path / "dut.csv"
    _synthetic_dut_like(data)
    models = tmp_path / "models" / "dut" / "VMC"
    train(TrainConfig(**TINY, variant="VMC", steps=64, data=str(data)), models)
    fitted = Population.midpoint().to_flat()
    (models / "result.json").write_text(json.dumps({"best": fitted, "nll": 1.0, "evaluations": []}))
    out = tmp_path / "demo" / "dut_pair.mp4"
    pair = load_set(data).pairs[1].pair_id
    assert demo_replay.main(["--models", str(models), "--pair", pair, "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert f"DUT pair {pair}" in printed and str(out) in printed
    assert iio.imread(out).shape[0] >= 2
    # A result.json without the fitted population is refused, naming the file.
    (models / "result.json").write_text(json.dumps({"nll": 1.0}))
    assert demo_replay.main(["--models", str(models), "--out", str(tmp_path / "y.mp4")]) == 2
    assert "result.json" in capsys.readouterr().err


def test_dut_replay_names_the_extraction_when_the_run_s_data_is_not_here(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The committed models record the path they were trained on, which a fresh clone does
    not have: the replay says how to extract it instead of failing on a missing file."""
    data = tmp_path / "dut.csv"
    _synthetic_dut_like(data)
    models = tmp_path / "models" / "dut" / "VMC"
    train(TrainConfig(**TINY, variant="VMC", steps=64, data=str(data)), models)
    (models / "result.json").write_text(json.dumps({"best": Population.midpoint().to_flat()}))
    data.unlink()
    assert demo_replay.main(["--models", str(models), "--out", str(tmp_path / "z.mp4")]) == 2
    err = capsys.readouterr().err
    assert "is not here" in err and "python -m data.extract --source" in err
    assert not (tmp_path / "z.mp4").exists()


CROWD_XY = (4.0, 3.0)  # m: a context pedestrian standing on the far pavement


def _with_a_crowd(path: Path) -> None:
    """The DUT-like set as format v2: each pair's clip holds one more pedestrian, standing at
    CROWD_XY for the pair's whole span."""
    s = load_set(path)
    pairs = []
    for p in s.pairs:
        n = len(p.t)
        crowd = ContextTracks(np.full(n, 7), np.full(n, KIND_PED), p.t.copy(), np.full(n, CROWD_XY[0]),
                              np.full(n, CROWD_XY[1]), np.zeros(n), np.full(n, math.pi / 2))
        pairs.append(dataclasses.replace(p, context=crowd))
    write_set(make_set(pairs, s.source, s.dt, s.pairs[0].site, extra=s.extra), path)


def test_dut_replay_of_a_pair_with_context_draws_its_crowd(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    _needs_gl()
    data = tmp_path / "dut.csv"
    _synthetic_dut_like(data)
    models = tmp_path / "models" / "dut" / "VMC"
    train(TrainConfig(**TINY, variant="VMC", steps=64, data=str(data)), models)  # K = 0, as the committed
    (models / "result.json").write_text(json.dumps({"best": Population.midpoint().to_flat()}))
    _with_a_crowd(data)
    assert load_set(data).has_context
    rendered = []
    real_render = demo_replay.render_episode
    monkeypatch.setattr(demo_replay, "render_episode", lambda tr, *a, **k: (rendered.append(tr),
                                                                           real_render(tr, *a, **k))[1])
    out = tmp_path / "demo" / "dut_pair.mp4"
    assert demo_replay.main(["--models", str(models), "--data", str(data), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "crowd replayed: 1 pedestrians, 0 vehicles" in printed and "not observed by the driver" in printed
    assert iio.imread(out).shape[0] >= 2
    (trace,) = rendered
    assert trace.context is not None and trace.context.valid[:21, 0].all()  # the pair's 21 samples
    np.testing.assert_allclose(trace.context.pos[0, 0], CROWD_XY)
    # The top view shows it: the context pedestrian's colour where the top camera projects it.
    w, h = 320, 240
    with EpisodeRenderer(trace, w, h) as r:
        cam = r.scene.model.camera("top_view")
        f = (h / 2) / math.tan(math.radians(float(cam.fovy[0])) / 2)
        depth = float(cam.pos[2]) - r.scene.dims.ped_height
        u, v = int(w / 2 + f * CROWD_XY[0] / depth), int(h / 2 - f * CROWD_XY[1] / depth)
        px = r.view(0, "top")[v, u].astype(int)
    assert (255 * np.asarray(CONTEXT_RGBA[KIND_PED][:3])).argmin() == 0  # cyan: green, blue >> red
    assert px[1] > px[0] + 80 and px[2] > px[0] + 80, px  # the pavement there is beige
