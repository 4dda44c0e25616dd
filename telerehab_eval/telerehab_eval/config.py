"""Parameter table of the evaluation (live node and offline scoring). No ROS."""
from __future__ import annotations

import math

from telerehab_common.run_params import COMMON_PARAMS
from telerehab_common.spec import ParamSpec

from .regions import REGION_PARAMS

__all__ = ["EVAL_PARAMS"]

EVAL_PARAMS = COMMON_PARAMS + (
    ParamSpec("scenario", "", "Scenario name written into the score"),
    ParamSpec("controller", "", "Controller name written into the score"),
    ParamSpec("strategy", "", "Torque-synthesis strategy written into the score"),
    ParamSpec("seed", 0, "Seed written into the score", low=0, high=2**31 - 1),
    ParamSpec("publish_period", 1.0, "Period of the live score [s]", 0.01, 3600.0),
    ParamSpec("telepresence", False, "Bilateral run: also score TP_max/TP_RMSE (4.25-4.26) "
              "of tau_p + tau_refl from region F (needs /master/tau_refl)"),
    ParamSpec("region_f_threshold", math.radians(0.5), "Region F starts when q_d,imp has moved "
              "this far from its value at the start of E [rad]", 1e-6, 1.0),
) + REGION_PARAMS     # the reference's timing: regions A-D per joint (regions.py)
