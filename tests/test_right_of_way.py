"""Right of way as a scenario setting (issue 28, deliverable 1): ``zebra`` is today's
simulation bit for bit, ``none`` zeroes the two crossing-priority terms and nothing else,
old runs load as ``zebra``, the scene drops its stripes, training takes the option and the
``leeds`` extent by name."""

from __future__ import annotations

import dataclasses
import hashlib
import json
from pathlib import Path

import mujoco
import numpy as np
import pytest

from fitting.experiments.grid import (
    ENCOUNTER_SPEED_KMH,
    GAP_SPEEDS_MPH,
    GAPS_S,
    KMH,
    MPH,
    TTAS_S,
    PedestrianStart,
    grid,
    split_inside,
)
from pedmujoco.sim.batch import BatchSim, SimConfig, draw_episode
from pedmujoco.sim.config import RIGHTS_OF_WAY
from pedmujoco.task.variants import VARIANTS, get_variant
from pedmujoco.world.extent import EXTENT_PRESETS
from pedmujoco.world.scene import CrossingScene
from pedmujoco.world.start_states import EmbeddedStartSampler, StartState
from training.runfolder.run_dir import read_run_config, sim_config_from_run
from training.runfolder.site import RunError, parse_extent, training_site
from training.settings.config import parse

ROOT = Path(__file__).resolve().parents[1]

# sha256 (first 16 hex digits) of the observations, rewards, reward terms and done flags of
# 6 seeded episodes x 120 steps of seeded random actions per variant, computed with the code
# before right_of_way existed (commit 47f17e2). Bit for bit: any change of arithmetic or draw
# order in the simulator changes them.
TODAY = {"NC": "49666c164d1ad7c9", "MC": "5fa85384aa2d5f6a", "VC": "0e55c9ff29e790df",
         "VMC": "7302b9377488075b", "MC_ped": "29c7560e92e54bb3", "VC_noise": "a8a51d317afe8bee",
         "VC_kalman": "4820602db4a5c903", "VC_gaze": "4b0179bef17e15aa",
         "VMC_time": "49972c40eb4820f1", "VMC_comfort": "c111713ec57bc3ce",
         "VMC_time_comfort": "e189812d37581227"}


def _seeded_steps(variant: str, cfg: SimConfig, n: int = 6, steps: int = 120, seed: int = 3,
                  starts: list[StartState] | None = None) -> list[dict[str, np.ndarray]]:
    """Every observation, reward, term and flag of ``steps`` seeded random steps, per step."""
    sim = BatchSim(n, get_variant(variant), cfg)
    sampler = EmbeddedStartSampler(cfg.geometry, extent=cfg.extent)
    for i in range(n):
        start = starts[i] if starts else None
        sim.reset_one(i, draw_episode(np.random.default_rng([seed, i]), sampler, cfg.max_steps,
                                      start=start))
    rng = np.random.default_rng(seed)
    b = sim.action_bounds
    out = []
    for _ in range(steps):
        o_ped, o_veh = sim.observe()
        a_ped = rng.uniform(b.ped_low, b.ped_high, (n, len(b.ped_low)))
        a_veh = rng.uniform(b.veh_low - 1, b.veh_high, (n, 1))
        info = sim.step(a_ped, a_veh)
        rec = {"obs_ped": o_ped, "obs_veh": o_veh, "ped_reward": info.ped_reward,
               "veh_reward": info.veh_reward, "ped_done": info.ped_done, "veh_done": info.veh_done,
               "collided": info.collided, "ended": info.ended}
        rec.update({f"ped_{k}": v for k, v in info.ped_terms.items()})
        rec.update({f"veh_{k}": v for k, v in info.veh_terms.items()})
        out.append(rec)
    return out


def _digest(variant: str, cfg: SimConfig) -> str:
    h = hashlib.sha256()
    order = ("obs_ped", "obs_veh")
    for rec in _seeded_steps(variant, cfg):
        for k in order:
            h.update(rec[k].tobytes())
        tail = [k for k in rec if k not in order]
        # the order the hash was taken in: rewards, ped terms, veh terms, flags
        names = ["ped_reward", "veh_reward", *[k for k in tail if k.startswith("ped_") and k not in
                                               ("ped_reward", "ped_done")],
                 *[k for k in tail if k.startswith("veh_") and k not in ("veh_reward", "veh_done")],
                 "ped_done", "veh_done", "collided", "ended"]
        for k in names:
            h.update(np.ascontiguousarray(rec[k]).tobytes())
    return h.hexdigest()[:16]


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_zebra_is_todays_simulation_bit_for_bit(variant: str) -> None:
    assert _digest(variant, SimConfig()) == TODAY[variant]
    assert _digest(variant, SimConfig(right_of_way="zebra")) == TODAY[variant]


def _priority_starts() -> list[StartState]:
    """Starts where both priority terms fire under zebra: a pedestrian at the kerb beside the
    zebra with a fast vehicle 12 m out (non-yield), one off the zebra walking onto the road."""
    return [StartState(0.0, -2.2, 1.0, 0.0, 12.0, 12.0), StartState(1.0, -2.0, 1.2, 0.0, 15.0, 13.0),
            StartState(-6.0, -2.0, 1.5, 0.0, 25.0, 5.0), StartState(5.0, -1.8, 1.5, 0.2, 28.0, 6.0)]


@pytest.mark.parametrize("variant", ["NC", "VMC", "VMC_time_comfort"])
def test_none_changes_only_the_nonyield_and_off_terms(variant: str) -> None:
    starts = _priority_starts()
    zebra = _seeded_steps(variant, SimConfig(), n=len(starts), steps=80, starts=starts)
    none = _seeded_steps(variant, SimConfig(right_of_way="none"), n=len(starts), steps=80, starts=starts)
    named = {"ped_off", "veh_nonyield"}
    assert any(np.any(r["veh_nonyield"] != 0) for r in zebra)  # the test bites: both fire
    assert any(np.any(r["ped_off"] != 0) for r in zebra)
    for z, n in zip(zebra, none, strict=True):
        assert set(z) == set(n)
        for k in named:
            np.testing.assert_array_equal(n[k], 0.0, err_msg=k)
        for k in set(z) - named - {"ped_reward", "veh_reward"}:
            np.testing.assert_array_equal(z[k], n[k], err_msg=k)
        # the reward is the sum of its terms, so it differs by exactly the named terms
        np.testing.assert_allclose(n["ped_reward"], z["ped_reward"] - z["ped_off"], rtol=0, atol=1e-12)
        np.testing.assert_allclose(n["veh_reward"], z["veh_reward"] - z["veh_nonyield"], rtol=0, atol=1e-12)


def test_the_setting_is_saved_and_old_runs_load_as_zebra(tmp_path: Path) -> None:
    for row in RIGHTS_OF_WAY:
        cfg = SimConfig(right_of_way=row)
        back = SimConfig.from_dict(json.loads(json.dumps(cfg.to_dict())))
        assert back == cfg and back.to_dict()["right_of_way"] == row
    old = SimConfig().to_dict()
    del old["right_of_way"]
    assert SimConfig.from_dict(old).right_of_way == "zebra"
    # a committed run's config as saved before the setting (the field absent)
    saved = json.loads((ROOT / "models" / "cqut" / "VMC" / "config.json").read_text())
    saved["sim"].pop("right_of_way", None)
    (tmp_path / "config.json").write_text(json.dumps(saved))
    d = read_run_config(tmp_path)
    assert "right_of_way" not in d["sim"]
    assert sim_config_from_run(d, "old").right_of_way == "zebra"
    with pytest.raises(ValueError, match="right_of_way"):
        SimConfig.from_dict({**old, "right_of_way": "pelican"})
    with pytest.raises(ValueError, match="right_of_way"):
        SimConfig(right_of_way="pelican")
    # the reward saved is the configured one; only the one paid changes
    none = SimConfig(right_of_way="none")
    zebra = SimConfig()
    assert none.reward == zebra.reward and zebra.reward_in_force() is zebra.reward
    assert none.reward_in_force().nonyield == 0.0 and none.reward_in_force().off_crossing == 0.0


def _stripes(scene: CrossingScene) -> list[str]:
    m = scene.model
    names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, i) or "" for i in range(m.ngeom)]
    return [n for n in names if n.startswith("zebra_stripe_")]


def test_a_plain_road_has_no_stripes_and_the_same_contacts() -> None:
    zebra, plain = CrossingScene(), CrossingScene(stripes=False)
    assert _stripes(zebra) and not _stripes(plain)
    x = np.array([0.0, 2.0, 0.5, 10.0])
    y = np.array([0.0, 0.5, 1.2, 0.0])
    np.testing.assert_array_equal(zebra.collides(x, y, np.zeros(4), np.zeros(4)),
                                  plain.collides(x, y, np.zeros(4), np.zeros(4)))


def test_training_takes_right_of_way_and_the_leeds_extent() -> None:
    cfg, _ = parse(["--right-of-way", "none", "--extent", "leeds"])
    site = training_site(cfg)
    assert site.sim_cfg.right_of_way == "none"
    assert site.sim_cfg.extent == EXTENT_PRESETS["leeds"] and site.sim_cfg.max_time == 25.0
    assert parse_extent("leeds") == EXTENT_PRESETS["leeds"]
    # the preset holds every cell of both experiments' default grids, standing or walking
    for walking in (False, True):
        ped = PedestrianStart(walking=walking)
        for cells in (grid([s * MPH for s in GAP_SPEEDS_MPH], GAPS_S),
                      grid([ENCOUNTER_SPEED_KMH * KMH], TTAS_S)):
            assert split_inside(cells, ped, site.sim_cfg)[1] == {}
    assert training_site(parse([])[0]).sim_cfg == SimConfig()  # the default run is today's
    with pytest.raises(RunError, match="--right-of-way 'pelican'"):
        training_site(dataclasses.replace(cfg, right_of_way="pelican"))
    with pytest.raises(RunError, match="leeds"):
        parse_extent("leedz")
