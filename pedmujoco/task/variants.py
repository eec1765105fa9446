"""Model variants as data: which human constraint is on (paper, "Model variants").

Each variant is one row of flags, so the finer ablations the paper proposes
(pedestrian-only motor, noise-only, Kalman-only, gaze-only) are one entry each
and no code branches on a variant's name.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Variant:
    """Which constraints are on. Visual: noise -> (kalman) -> (acuity + gaze). Motor: the rest."""

    name: str
    noise: bool = False
    """Eq. (1): the other agent's position is seen through angular noise nu."""
    kalman: bool = False
    """Bayesian perception: a Kalman filter turns the noisy input into a belief."""
    acuity: bool = False
    """Eq. (2): the pedestrian chooses a gaze; noise grows with eccentricity (Watson 2014)."""
    ped_ballistic: bool = False
    """Walking speed changes only at the onset of a ballistic step."""
    ped_effort: bool = False
    """Walking-effort penalty -w_ped * U at each new step (Carlisle 2023)."""
    veh_lowpass: bool = False
    """Driver acceleration follows the target through a low-pass with w_veh."""
    time_cost: bool = False
    """Opt-in: each agent's time-cost coefficient (c_time_ped, c_time_veh, 1/s) is a non-policy
    parameter drawn per episode and observed, instead of the paper's fixed 0.5."""
    veh_comfort: bool = False
    """Opt-in: the driver pays c_comfort_veh * a^2 * dt per step (a = its actual acceleration)."""

    def __post_init__(self) -> None:
        if (self.kalman or self.acuity) and not self.noise:
            raise ValueError(f"variant {self.name}: kalman/acuity need noise=True")

    @property
    def visual(self) -> bool:
        return self.noise

    @property
    def motor(self) -> bool:
        return self.ped_ballistic or self.ped_effort or self.veh_lowpass

    @property
    def params(self) -> tuple[str, ...]:
        """Non-policy parameters this variant uses, in canonical order."""
        out = []
        if self.noise:
            out += ["nu_ped", "nu_veh"]
        if self.ped_effort:
            out.append("w_ped")
        if self.veh_lowpass:
            out.append("w_veh")
        if self.time_cost:
            out += ["c_time_ped", "c_time_veh"]
        if self.veh_comfort:
            out.append("c_comfort_veh")
        return tuple(out)


_VISUAL = dict(noise=True, kalman=True, acuity=True)
_MOTOR = dict(ped_ballistic=True, ped_effort=True, veh_lowpass=True)

VARIANTS: dict[str, Variant] = {
    v.name: v
    for v in (
        Variant("NC"),
        Variant("MC", **_MOTOR),
        Variant("VC", **_VISUAL),
        Variant("VMC", **_VISUAL, **_MOTOR),
        # Finer ablations proposed in the paper's Discussion.
        Variant("MC_ped", ped_ballistic=True, ped_effort=True),
        Variant("VC_noise", noise=True),
        Variant("VC_kalman", noise=True, kalman=True),
        Variant("VC_gaze", noise=True, acuity=True),
        # Opt-in parameters the paper's Discussion proposes to fit (issue 15).
        Variant("VMC_time", **_VISUAL, **_MOTOR, time_cost=True),
        Variant("VMC_comfort", **_VISUAL, **_MOTOR, veh_comfort=True),
        Variant("VMC_time_comfort", **_VISUAL, **_MOTOR, time_cost=True, veh_comfort=True),
    )
}

PAPER_VARIANTS = ("NC", "MC", "VC", "VMC")


def get_variant(name: str | Variant) -> Variant:
    """Look a variant up by name; a clear error lists the known ones."""
    if isinstance(name, Variant):
        return name
    try:
        return VARIANTS[name]
    except KeyError:
        raise ValueError(f"unknown variant {name!r}; known: {', '.join(VARIANTS)}") from None
