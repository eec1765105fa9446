"""The named rows of the simulator's matrices: the raw feature matrix, the per-episode values,
the coordinates each agent perceives of the other.

Why a module: the names are the contract between the simulator (which fills the rows), the
observation plan (``pedmujoco.task.observations``, which picks and scales them), the batched
reset (which fills ``EPISODE_ROWS``) and the traces (which read them by name); they change
without any of the stepping code changing.
"""

from __future__ import annotations

import numpy as np

PERCEIVED = ("veh_x", "ped_x", "ped_y")
"""The coordinates each agent tracks of the other, the columns of a ``Percept``:
the pedestrian tracks the vehicle's x; the driver tracks the pedestrian's x and y."""


# Rows of the raw feature matrix that observe() builds each step, physical units.
STATE_ROWS = ("t", "ped_x", "ped_y", "ped_speed", "ped_heading", "gaze", "step_time_left",
              "veh_x", "veh_speed", "veh_accel", "veh_target_accel")
PERCEPT_ROWS = ("veh_x_est", "ped_x_est", "ped_y_est",  # Percept.pos, columns as PERCEIVED
                "veh_speed_est", "ped_vx_est", "ped_vy_est",  # .vel (vehicle speed = -vel)
                "veh_x_var", "ped_x_var", "ped_y_var",  # .pos_var
                "veh_speed_var", "ped_vx_var", "ped_vy_var")  # .vel_var
EPISODE_ROWS = ("nu_ped", "nu_veh",  # constant over an episode; eq. (1) reads nu_ped..nu_veh by name
                "w_ped", "w_veh",
                "mu_nu_ped", "sigma_nu_ped", "mu_w_ped", "sigma_w_ped",
                "mu_nu_veh", "sigma_nu_veh", "mu_w_veh", "sigma_w_veh",
                "c_time_ped", "c_time_veh", "c_comfort_veh",  # opt-in (pedmujoco.humans.params)
                "mu_c_time_ped", "sigma_c_time_ped", "mu_c_time_veh", "sigma_c_time_veh",
                "mu_c_comfort_veh", "sigma_c_comfort_veh")
"""The per-episode values (individual parameters, population statistics), each stored once,
as one row of ``BatchSim.episode``; read them with ``BatchSim.episode_value(name)``."""
RAW_ROWS = STATE_ROWS + PERCEPT_ROWS + EPISODE_ROWS
EPISODE_ROW = {name: r for r, name in enumerate(EPISODE_ROWS)}
RAW_SIGN = np.array([-1.0 if name == "veh_speed_est" else 1.0 for name in RAW_ROWS])[:, None]
"""(len(RAW_ROWS), 1): the sign each raw row is read with (the percept holds the vehicle's
velocity along +x, the feature ``veh_speed_est`` its speed)."""


def row_span(first: str, last: str) -> slice:
    """Rows ``first``..``last`` of ``EPISODE_ROWS`` as a slice (a view, no copy per step)."""
    a, b = EPISODE_ROW[first], EPISODE_ROW[last]
    if b != a + 1:
        raise ValueError(f"EPISODE_ROWS must hold {first} and {last} next to each other")
    return slice(a, b + 1)


NU_ROWS = row_span("nu_ped", "nu_veh")  # eq. (1): rows (observer pedestrian, observer driver)
