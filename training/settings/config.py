"""Training settings: one dataclass, a docstring per field, parsed from the command line.

Defaults are chosen for wall-clock speed on a 2-core CPU (docs/training.md has the
measurements behind them); ``--preset paper`` gives the paper's hyper-parameter table
(net [256, 128, 64], lr 1e-3, gamma 0.995, batch 8192). Every field is written to the
run folder's ``config.json``, so a run can be resumed, loaded and audited.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import numbers
from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import Any

from pedmujoco.sim.config import INITIAL_BELIEFS
from pedmujoco.task.variants import VARIANTS, get_variant
from pedmujoco.tools.settings_cli import add_fields, field_docs
from training.settings.context import CONTEXT_SETTINGS, CONTEXT_SHARE, check_context
from training.settings.presets import BEFORE_ISSUE_16, LEGACY, PRESETS  # noqa: F401 - their home was here
from training.settings.time_preference import check_time_preference

ADAMS = ("fused", "foreach", "loop")
"""The values of ``TrainConfig.adam``."""
WARMUPS = ("box", "neutral")  # the values of TrainConfig.warmup
LEARNER_RNGS = ("own", "shared")
"""The values of ``TrainConfig.learner_rng`` (training.sac.learner_rng)."""

DEVICES = ("cpu", "cuda", "auto")
"""The values of ``TrainConfig.device`` (training.runfolder.agents.resolve_device maps them to torch's)."""


@dataclass(frozen=True)
class TrainConfig:
    """Settings of one SAC training run of both agents."""

    variant: str = "VMC"
    """Model variant (NC, MC, VC, VMC or an ablation in pedmujoco.task.variants.VARIANTS)."""
    seed: int = 0
    """Seed of every generator of the run (episodes, warm-up actions, SB3/torch)."""
    steps: int = 600_000
    """Total joint environment steps (one step of one episode = one step; both agents act in it)."""
    n_envs: int = 16
    """Episodes stepped in parallel through one BatchSim (batched actor calls)."""
    net_arch: tuple[int, ...] = (64, 64)
    """Hidden layers of actor and critics (ReLU). Small: on 2 CPU cores SB3's gradient step
    costs about 4 ms at [64, 64] versus 10 ms at the paper's [256, 128, 64]."""
    learning_rate: float = 1e-3
    """Adam learning rate of actor, critics and entropy coefficient (the paper's 1e-3)."""
    gamma: float = 0.99
    """Discount factor per 0.1 s control step (horizon about 10 s)."""
    time_preference: str = "undiscounted"
    """How the learners' rewards carry the time preference (training.settings.time_preference):
    'undiscounted' (the default since issue 27) = every reward term undone of the discount
    and the time limit terminal, so the named time cost is the only one and the policy
    maximises the plain sum of the env's rewards; 'discounted' = the env's rewards (the
    paper's objective, --preset paper; runs before issue 27); 'neutral_arrival' = only the
    arrival reward undone of the discount. Measured in docs/training.md "Time preference"."""
    batch_size: int = 512
    """Minibatch size of one gradient step. 512 with ``gradient_steps`` 2: as many transitions
    as four of 256 for 60 % of the CPU (docs/training.md "Batch against gradient steps")."""
    buffer_size: int = 300_000
    """Replay-buffer capacity per agent, transitions."""
    learning_starts: int = 5_000
    """Joint environment steps of uniform random actions before the first gradient step."""
    warmup: str = "neutral"
    """The warm-up actions' range (training.sac.warmup): 'neutral' = symmetric about 0 where
    the Box spans 0 (the driver's [-3, 3] m/s^2); 'box' = the Box (runs before, --preset paper)."""
    train_every: int = 1
    """Batched simulator steps between two training calls (train every n_envs*train_every env steps)."""
    gradient_steps: int = 2
    """Gradient steps per model per training call; with the defaults one gradient step of 512
    per 8 agent transitions (gradient steps, not simulation, are what training time is made of)."""
    tau: float = 0.02
    """Polyak coefficient of the target critics per gradient step. 0.02, not SB3's 0.005: the
    targets trail by ~25 training calls instead of 100; VMC reached 95 % success in 300k-350k
    env steps instead of 375k-500k (docs/training.md "The target critics' rate made 0.02")."""
    ent_coef: str = "auto"
    """SAC entropy coefficient: 'auto' (learned, SB3 default) or a number."""
    torch_threads: int = 1
    """torch.set_num_threads: 1 measured as fast as 2 for these small nets and leaves a core free."""
    device: str = "cpu"
    """Where SB3's SAC trains: 'cpu', 'cuda' (an error without a CUDA GPU) or 'auto' (cuda
    when torch sees one, else cpu). cpu by default: the speed settings here were measured
    on a 2-core CPU; the paper preset asks for 'auto' (its batch of 8192 is a GPU batch)."""
    learner_processes: int = 2
    """1 = both agents' SAC learn in the training process, one after the other; 2 = the
    vehicle's learns in a child process at the same time (training.sac.learners; 1.4-1.8x
    here, no policy lag). With learner_rng 'own' the two give the same run bit for bit, so it
    may change on --resume. 1 where cores are shared out otherwise (the study's tasks)."""
    learner_rng: str = "own"
    """'own' = each learner draws its minibatches and its actions from its own random stream
    (needed by learner_processes 2); 'shared' = both use the process's global generators, as
    runs made before this setting did (training.sac.learner_rng)."""
    adam: str = "fused"
    """torch's Adam implementation for actor and critics: 'fused' (one kernel per step, about
    10% faster per gradient step here), 'foreach' or 'loop' (torch's CPU default, the runs
    made before this setting). Same algorithm, other rounding."""
    eval_every: int = 25_000
    """Joint environment steps between evaluations (deterministic actions, fixed fresh start states)."""
    eval_episodes: int = 200
    """Evaluation episodes, all stepped at once through one BatchSim."""
    log_every: int = 5_000
    """Joint environment steps between rows of progress.csv."""
    checkpoint_every: int = 100_000
    """Joint environment steps between atomic checkpoints (models, replay buffers, state)."""
    checkpoint_minutes: float = 5.0
    """Wall-clock minutes between atomic checkpoints as well (0 = steps only): what a hard kill
    (kill -9) can lose at most, whatever the machine's speed (docs/reliability.md)."""
    stop_success: float = 0.0
    """Stop early once an evaluation reaches this success rate (0 = never; bench uses 0.95)."""
    max_minutes: float = 0.0
    """Stop (with a checkpoint) after this many minutes of training wall-clock (0 = no limit)."""
    rerun_every: int = 0
    """Every this many joint environment steps, record ``rerun_rollouts`` deterministic
    evaluation rollouts to ``rerun/step_<N>.rrd`` via pedmujoco.views.record (0 = off)."""
    rerun_rollouts: int = 4
    """Rollouts per rerun recording (fixed evaluation start states)."""
    max_cpu_minutes: float = 0.0
    """Stop (with a checkpoint) after this many minutes of process CPU time (0 = no limit): the
    budget that means the same on a shared, loaded machine as on an idle one."""
    data: str = ""
    """Canonical data set (CSV with meta.json): its start-state KDE and site geometry; '' = embedded."""
    extent: str = ""
    """Scenario extent (pedmujoco.world.extent.ScenarioExtent): '' = derived from --data's start states
    with 10% margins (the default extent without --data); 'default' = the paper's extent, 'leeds'
    = the paper's Leeds traffic (pedmujoco.world.extent.EXTENT_PRESETS); or a
    JSON object or JSON file of extent fields, e.g. '{"approach_length": 100}' (missing fields:
    the default). Data start states outside an explicit extent are an error."""
    initial_belief: str = "fixation"
    """The pedestrian's belief of the vehicle at an episode's start (SimConfig.initial_belief):
    'fixation' = from a look at the vehicle (the default), 'paper' = the paper's literal gaze 0
    (docs/environment.md "Initial belief"). Saved with the run's simulation, so fitting and
    evaluation of the run start their rollouts the same way."""
    right_of_way: str = "zebra"
    """Crossing priority (SimConfig.right_of_way): 'zebra' = the pedestrian's (the driver's
    non-yield penalty, the off-zebra cost; runs before the setting), 'none' = nobody's (both
    terms 0). Not observed: each setting is its own run (docs/environment.md "Right of way")."""
    tensorboard: bool = True
    """Write SB3's and the trainer's scalars for both agents to RUN/tensorboard/<agent>
    (training.sac.tb_log); --no-tensorboard turns it off."""
    hr_lambda: float = 0.0
    """Human regulariser's weight (issue 32): each actor minimises SAC's loss + hr_lambda *
    KL(pi || pi_BC), pi_BC the --hr-bc policy on the true state (docs/training.md "Human
    regulariser"); one value for both agents. 0 = off: the run before the setting, bit for bit."""
    hr_bc: str = ""
    """BC folder (python -m training.bc, another site's allowed) the actors are kept near
    when hr_lambda > 0; ignored at 0."""
    hr_bc_sd: float = 0.2
    """pi_BC's sd in the actor's pre-tanh action space (near a Box's centre, in SB3's [-1, 1] units)."""
    context_k: int = 0
    """Context pedestrians the driver observes (the nearest K ahead in its lane); > 0 needs a v2
    --data set, whose segments' context some episodes replay; 0 = no context (as before)."""
    context_share: float = CONTEXT_SHARE
    """With context_k > 0: the share of episodes started from a data segment with its context
    replayed, the others from the KDE on an empty road (0.5: as many of each)."""
    context_obstacles: float = 0.0
    """With context_k > 0: the share of those empty-road episodes given one synthetic pedestrian
    who crosses the lane near the crossing and stands in it for up to 12 s
    (training.runfolder.lane_obstacle: the case the data's crowd never teaches); 0 = none."""

    def __post_init__(self) -> None:
        get_variant(self.variant)  # raises with the known names
        if self.initial_belief not in INITIAL_BELIEFS:
            raise ValueError(f"setting initial_belief (--initial-belief) must be one of "
                             f"{', '.join(INITIAL_BELIEFS)}, got {self.initial_belief!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, numbers.Integral) or self.seed < 0:
            raise ValueError(f"setting seed (--seed) must be an integer >= 0, got {self.seed!r}")
        if not self.checkpoint_minutes >= 0:
            raise ValueError(f"setting checkpoint_minutes (--checkpoint-minutes) must be >= 0, got "
                             f"{self.checkpoint_minutes!r}")
        positive = ("steps", "n_envs", "batch_size", "buffer_size", "train_every", "gradient_steps",
                    "torch_threads", "eval_every", "eval_episodes", "log_every", "checkpoint_every")
        for name in positive:
            if int(getattr(self, name)) <= 0:
                raise ValueError(f"setting {name} must be > 0, got {getattr(self, name)!r}")
        if self.rerun_every < 0 or self.rerun_rollouts <= 0:
            raise ValueError("setting rerun_every must be >= 0 and rerun_rollouts > 0")
        if self.learner_processes not in (1, 2):
            raise ValueError(f"setting learner_processes (--learner-processes) must be 1 or 2, got "
                             f"{self.learner_processes!r}")
        for name, known in (("learner_rng", LEARNER_RNGS), ("adam", ADAMS), ("warmup", WARMUPS)):
            if getattr(self, name) not in known:
                raise ValueError(f"setting {name} (--{name.replace('_', '-')}) must be one of "
                                 f"{', '.join(known)}, got {getattr(self, name)!r}")
        if self.learner_processes == 2 and self.learner_rng != "own":
            raise ValueError("setting learner_processes 2 needs learner_rng 'own' (two processes cannot "
                             "share one random stream)")
        check_time_preference(self.time_preference)
        if not 0.0 <= self.stop_success <= 1.0:
            raise ValueError(f"setting stop_success (--stop-success) must be in [0, 1], got "
                             f"{self.stop_success!r}")
        if self.device not in DEVICES:
            raise ValueError(f"setting device must be one of {DEVICES}, got {self.device!r}")
        if self.learning_starts < 0:
            raise ValueError(f"setting learning_starts must be >= 0, got {self.learning_starts}")
        if not self.net_arch or any(int(h) <= 0 for h in self.net_arch):
            raise ValueError(f"setting net_arch needs positive layer sizes, got {self.net_arch!r}")
        for name in ("gamma", "tau"):
            if not (0.0 < getattr(self, name) <= 1.0):
                raise ValueError(f"setting {name} must be in (0, 1], got {getattr(self, name)}")
        if self.learning_rate <= 0:
            raise ValueError(f"setting learning_rate must be > 0, got {self.learning_rate}")
        if not (math.isfinite(self.hr_lambda) and self.hr_lambda >= 0):
            raise ValueError(f"setting hr_lambda (--hr-lambda) must be a number >= 0, got {self.hr_lambda!r}")
        if self.hr_lambda > 0 and not self.hr_bc:
            raise ValueError("setting hr_lambda (--hr-lambda) > 0 needs a BC folder (--hr-bc PATH)")
        if not (math.isfinite(self.hr_bc_sd) and self.hr_bc_sd > 0):
            raise ValueError(f"setting hr_bc_sd (--hr-bc-sd) must be a number > 0, got {self.hr_bc_sd!r}")
        check_context(self.context_k, self.context_share, self.data, self.context_obstacles)
        if self.ent_coef != "auto" and not self.ent_coef.startswith("auto_"):
            try:
                float(self.ent_coef)
            except ValueError:
                raise ValueError(f"setting ent_coef must be 'auto' or a number, got "
                                 f"{self.ent_coef!r}") from None

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["net_arch"] = list(self.net_arch)
        for name in () if self.context_k else CONTEXT_SETTINGS:  # no context: saved as before
            del d[name]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str = "config") -> TrainConfig:
        """Inverse of :meth:`to_dict`; unknown keys are an error naming ``where``."""
        names = {f.name for f in fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"{where}: unknown setting(s) {sorted(unknown)}")
        d = {**LEGACY, **d}  # a run saved before a setting existed ran as LEGACY says
        if "net_arch" in d:
            d["net_arch"] = tuple(int(h) for h in d["net_arch"])
        return cls(**d)




def build_parser(prog: str = "python -m training.sac") -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog=prog, description="Train pedestrian and vehicle SAC agents "
                                "together from the same joint episodes.")
    docs = field_docs(TrainConfig)
    add_fields(p, TrainConfig, given_only=True, skip=("rerun_every", "variant", "tensorboard"))
    p.add_argument("--variant", type=str, default=None,
                   help=f"{docs['variant']} (default: 'VMC'); known: {', '.join(VARIANTS)}")
    p.add_argument("--rerun", "--rerun-every", dest="rerun_every", type=int, default=None, metavar="N",
                   help=f"{docs['rerun_every']} (default: 0)")
    p.add_argument("--preset", choices=sorted(PRESETS), default=None,
                   help="'paper': the paper's table (net [256,128,64], lr 1e-3, gamma 0.995, batch 8192; "
                        "device auto)")
    p.add_argument("--out", default=None, help="run folder (default runs/<variant>-<seed>-<time>); "
                   "must be new or empty")
    p.add_argument("--resume", default=None, metavar="DIR",
                   help="continue the run in DIR from its last checkpoint (replay buffers included); "
                        "only --steps and the stopping settings may change")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-tensorboard", dest="tensorboard", action="store_false", default=None,
                   help="write no TensorBoard event files (default: RUN/tensorboard/<agent>)")
    return p


#: Settings that may differ on --resume (they change when to stop or how fast, not what is
#: learned: learner_processes gives the same run bit for bit, training.sac.learners).
RESUMABLE = ("learner_processes", "steps", "stop_success", "max_minutes", "max_cpu_minutes", "eval_every",
             "log_every", "checkpoint_every", "checkpoint_minutes", "rerun_every", "rerun_rollouts",
             "tensorboard")


def explicit_overrides(ns: argparse.Namespace) -> dict[str, Any]:
    """The settings given on the command line (None or absent = not given: a command may
    leave some fields out of its options, as bench/train_speed.py does)."""
    out: dict[str, Any] = {}
    for f in fields(TrainConfig):
        v = getattr(ns, f.name, None)
        if v is not None:
            out[f.name] = tuple(v) if f.name == "net_arch" else v
    return out


def config_from_args(ns: argparse.Namespace) -> TrainConfig:
    """Defaults, then the preset, then the explicit options."""
    d: dict[str, Any] = {}
    if ns.preset:
        d.update(PRESETS[ns.preset])
    d.update(explicit_overrides(ns))
    return TrainConfig(**d)


def parse(argv: Sequence[str] | None = None) -> tuple[TrainConfig, argparse.Namespace]:
    ns = build_parser().parse_args(argv)
    return config_from_args(ns), ns
