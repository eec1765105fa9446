"""The belief at a rollout's start (issue 15): a look at the vehicle, the paper's literal
reading as an option, and the initial speed sd from the data's speed variability."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from data.derived.pair_sim import sim_config_for, speed_belief_sds
from pedmujoco.humans.params import PARAM_NAMES, Population
from pedmujoco.humans.vision import acuity_noise_factor, eccentricity_deg, position_noise_sd
from pedmujoco.sim.batch import BatchSim, SimConfig, draw_episode
from pedmujoco.task.variants import get_variant
from pedmujoco.world.start_states import EmbeddedStartSampler, StartState

NU_PED = 0.05  # rad


def _reset(start: StartState, cfg: SimConfig, variant: str = "VMC") -> BatchSim:
    pop = Population.midpoint()
    pop = Population(mu={**pop.mu, "nu_ped": NU_PED}, sigma={p: 0.0 for p in PARAM_NAMES})
    sim = BatchSim(1, get_variant(variant), cfg)
    sim.reset_one(0, draw_episode(np.random.default_rng(3), EmbeddedStartSampler(), cfg.max_steps,
                                  population=pop, start=start))
    return sim


def _expected_sd(start: StartState, cfg: SimConfig, ecc_deg: float) -> float:
    """Eq. (1) for the pedestrian observing the vehicle, times eq. (2) at ``ecc_deg``."""
    d = math.hypot(start.ped_x - start.veh_x, start.ped_y)
    eq1 = float(position_noise_sd(abs(start.veh_x), d, cfg.dims.ped_eye_height, NU_PED))
    return eq1 * float(acuity_noise_factor(ecc_deg))


@pytest.mark.parametrize("heading_deg", [0.0, -60.0])
def test_the_initial_belief_is_that_of_a_look_at_the_vehicle(heading_deg: float) -> None:
    # Facing +y the vehicle (bearing 78.7 deg) is within the 90 deg gaze range: the look
    # puts it on the fovea. Facing 60 deg away from it, the look is stopped at 90 deg and
    # leaves it 48.7 deg eccentric.
    start = StartState(0.0, -5.0, 1.2, math.radians(heading_deg), 25.0, 8.0)
    cfg = SimConfig()
    sim = _reset(start, cfg)
    bearing = math.degrees(math.atan2(25.0, 5.0))
    ecc = max(bearing - heading_deg - 90.0, 0.0)
    got_ecc = float(eccentricity_deg(0.0, -5.0, sim.ped.heading[0] + sim.ped.gaze[0], 25.0, 0.0))
    assert got_ecc == pytest.approx(ecc, abs=1e-9)
    sd = math.sqrt(float(sim.percept.veh_x_var[0]))
    assert sd == pytest.approx(_expected_sd(start, cfg, ecc), rel=1e-9)


def test_the_papers_reading_looks_straight_ahead_and_knows_much_less() -> None:
    start = StartState(0.0, -5.0, 1.2, 0.0, 25.0, 8.0)
    paper = _reset(start, SimConfig(initial_belief="paper"))
    look = _reset(start, SimConfig())
    assert paper.ped.gaze[0] == 0.0
    ecc = math.degrees(math.atan2(25.0, 5.0))  # the vehicle's bearing from straight ahead
    sd_paper = math.sqrt(float(paper.percept.veh_x_var[0]))
    assert sd_paper == pytest.approx(_expected_sd(start, SimConfig(), ecc), rel=1e-9)
    assert sd_paper > 10 * math.sqrt(float(look.percept.veh_x_var[0]))  # eq. (2) at 79 deg: x 50 and more
    # Without acuity there is no gaze: both readings give the same belief.
    a = _reset(start, SimConfig(initial_belief="paper"), "VC_kalman")
    b = _reset(start, SimConfig(), "VC_kalman")
    np.testing.assert_array_equal(a.belief.x, b.belief.x)


def test_the_option_is_saved_and_old_runs_keep_the_papers_reading() -> None:
    cfg = SimConfig(initial_belief="paper")
    assert SimConfig.from_dict(cfg.to_dict()) == cfg
    assert SimConfig.from_dict(SimConfig().to_dict()).initial_belief == "fixation"
    legacy = {k: v for k, v in SimConfig().to_dict().items() if k != "initial_belief"}
    assert SimConfig.from_dict(legacy).initial_belief == "paper"
    with pytest.raises(ValueError, match="initial_belief"):
        SimConfig.from_dict({"initial_belief": "glance"}, where="run/config.json")
    with pytest.raises(ValueError, match="initial_belief"):
        SimConfig(initial_belief="glance")


def _data(ped: list[np.ndarray], veh: list[np.ndarray]) -> SimpleNamespace:
    return SimpleNamespace(pairs=[SimpleNamespace(ped_speed=p, veh_speed=v) for p, v in zip(ped, veh,
                                                                                              strict=True)])


def test_the_initial_speed_sd_is_the_datas_speed_variability() -> None:
    rng = np.random.default_rng(0)
    ped = [rng.normal(1.4, 0.2, 40) for _ in range(5)]
    veh = [rng.normal(3.0, 1.1, 40) + i for i in range(5)]  # between-pair spread counts too
    data = _data(ped, veh)
    cfg = sim_config_for(data, 0.1, 20)
    assert cfg.ped_speed_belief_sd == pytest.approx(np.std(np.concatenate(ped), ddof=1))
    assert cfg.veh_speed_belief_sd == pytest.approx(np.std(np.concatenate(veh), ddof=1))
    # ... and it is the belief's speed sd at reset.
    sim = _reset(StartState(0.0, -5.0, 1.2, 0.0, 25.0, 8.0), cfg)
    assert math.sqrt(float(sim.percept.veh_speed_var[0])) == pytest.approx(cfg.veh_speed_belief_sd)
    assert sim_config_for(None, 0.1, 20).veh_speed_belief_sd == SimConfig().veh_speed_belief_sd
    # A speed column without variability says nothing: the constant stays.
    assert set(speed_belief_sds(_data(ped, [np.full(40, 5.0)] * 5))) == {"ped_speed_belief_sd"}


def test_training_takes_the_initial_belief_and_saves_it_with_the_runs_simulation() -> None:
    from training.runfolder.site import training_site
    from training.settings.config import TrainConfig, build_parser, config_from_args

    cfg = config_from_args(build_parser().parse_args(["--initial-belief", "paper"]))
    assert cfg.initial_belief == "paper"
    assert training_site(cfg).sim_cfg.initial_belief == "paper"
    assert training_site(TrainConfig()).sim_cfg.initial_belief == "fixation"
    with pytest.raises(ValueError, match="--initial-belief"):
        TrainConfig(initial_belief="glance")


@pytest.mark.parametrize("trained", ["paper", "fixation"])
def test_evaluation_starts_a_run_from_its_own_initial_belief_unless_told(tmp_path, trained: str) -> None:
    from data.canonical.load import load_set
    from fitting.evaluation.models import ModelSpec
    from fitting.evaluation.report import evaluate
    from pedmujoco.envs.policy import ConstantPolicy
    from tests.test_evaluate import _write

    data = load_set(_write(tmp_path))
    pol = ConstantPolicy("VMC")
    pol.sim_config = SimConfig(initial_belief=trained)  # type: ignore[attr-defined]
    spec = ModelSpec("VMC", "run", pol, None, "n/a")
    own = evaluate(data, [spec], tmp_path / "own", repeats=1, make_figures=False)
    assert own["meta"]["initial_belief"] == {"VMC": trained}
    other = "fixation" if trained == "paper" else "paper"
    told = evaluate(data, [spec], tmp_path / "told", repeats=1, make_figures=False, initial_belief=other)
    assert told["meta"]["initial_belief"] == {"VMC": other}
