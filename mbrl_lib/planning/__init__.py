"""Planning with a learned model: batched imagination, random shooting, CEM, iCEM, MPPI (registered
by name: :data:`PLANNERS`), the MPC policy.

>>> from mbrl_lib.planning import CEM, MPCPolicy
>>> planner = CEM(1000, 15, num_iters=4, num_elites=50, alpha=1.0,
...               act_low=task.act_low, act_high=task.act_high, seed=0)   # doctest: +SKIP
>>> policy = MPCPolicy(model, task, planner)                               # doctest: +SKIP
>>> actions = policy(obs)   # (n_envs, obs_dim) numpy -> (n_envs, act_dim)  # doctest: +SKIP
"""

from mbrl_lib.planning.base import Objective, Planner
from mbrl_lib.planning.cem import CEM
from mbrl_lib.planning.icem import ICEM
from mbrl_lib.planning.imagination import (
    CPU_CHUNK_SIZE,
    PROPAGATIONS,
    ImaginedReturn,
    imagine_returns,
)
from mbrl_lib.planning.mpc import MPCPolicy
from mbrl_lib.planning.mppi import MPPI
from mbrl_lib.planning.noise import colored_noise
from mbrl_lib.planning.registry import (
    PLANNERS,
    build_planner,
    planner_config_fields,
    register_planner,
)
from mbrl_lib.planning.shooting import RandomShooting

__all__ = [
    "CEM",
    "CPU_CHUNK_SIZE",
    "ICEM",
    "PLANNERS",
    "MPPI",
    "PROPAGATIONS",
    "ImaginedReturn",
    "MPCPolicy",
    "Objective",
    "Planner",
    "RandomShooting",
    "build_planner",
    "colored_noise",
    "imagine_returns",
    "planner_config_fields",
    "register_planner",
]
