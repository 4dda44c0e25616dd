"""The regions of the reference motion (Tables 5.1 and 5.6), from the reference's
timing parameters. No ROS; the one place the evaluator, the offline scorer and the
launcher take the region boundaries from.

Per joint, regions A-D split the run by time:

- A ``[0, oscillation_end)``: oscillation, the adaptation period (0-48 s);
- B ``[oscillation_end, step_start)``: hold at the trough;
- C ``[step_start, step_start + (step_count - 1) step_interval + step_ramp)``: the
  increments, up to the end of the last one (joint 2: 120-124 s as in Table 5.6; joint 1:
  60-89.5 s, where Table 5.1 says 94 s: the last 4.5 s hold at 90 deg and are counted in
  D, since our increments are 4 s ramps, docs/assumptions.md);
- D from the end of C to the end of the run.

Bilateral runs add E (from ``bilateral_start``) and F (detected, metrics.TelepresenceScore),
both to the end of the run and inside D (Table 5.11).
"""
from __future__ import annotations

from telerehab_common.run_params import REFERENCE_TIMING_PARAMS
from telerehab_common.spec import ParamError

__all__ = ["REGION_PARAMS", "REGION_KEYS", "TIMED", "reference_timing", "region_starts",
           "format_regions"]

TIMED = ("A", "B", "C", "D")

# The reference's timing parameters (telerehab_common.run_params, the reference node's own
# table); the launcher and the in-process engines copy the reference's values into the
# evaluator (``reference_timing``).
REGION_PARAMS = REFERENCE_TIMING_PARAMS
REGION_KEYS = tuple(s.name for s in REGION_PARAMS)
_DEFAULTS = {s.name: s.default for s in REGION_PARAMS}


def reference_timing(reference_values: dict) -> dict:
    """The region parameters out of a reference node's values (those it has)."""
    return {k: reference_values[k] for k in REGION_KEYS if k in reference_values}


def _per_joint(values: dict, name: str, n: int) -> list[float]:
    v = [float(x) for x in values[name]]
    if len(v) != n and len(v) > n and values[name] == _DEFAULTS[name]:
        v = v[:n]          # the default (exo: elbow, wrist) of a 1-joint run: the elbow's
    if len(v) != n:
        raise ParamError(f"{name}: expected {n} values (one per joint), got {len(v)}")
    return v


def region_starts(values: dict, n: int) -> list[tuple[float, float, float]]:
    """Per joint, the starts of regions B, C and D [s] (A starts at 0, D ends with the
    run); ``values`` holds REGION_KEYS (flat names)."""
    osc = float(values["oscillation_end"])
    start, count, interval, ramp = (_per_joint(values, k, n) for k in REGION_KEYS[1:])
    out = []
    for i in range(n):
        c_end = start[i] + max(count[i] - 1.0, 0.0) * interval[i] + (ramp[i] if count[i] else 0.0)
        b, c, d = osc, max(osc, start[i]), max(osc, start[i], c_end)
        out.append((b, c, d))
    return out


def format_regions(regions: dict[str, dict]) -> str:
    """The per-region scores (``regions`` of a score: per joint name, per region) as a
    text table (degrees, N m)."""
    def n(x, d=2):
        return "-" if x is None else f"{x:.{d}f}"
    lines = [f"{'joint':<8} {'region':<6} {'from [s]':>9} {'to [s]':>8} {'xi_max [deg]':>13} "
             f"{'xi_RMSE [deg]':>14} {'TP_max [Nm]':>12} {'TP_RMSE [Nm]':>13}"]
    for joint, per_region in regions.items():
        for name, r in per_region.items():
            end = "end" if r["end_s"] is None else n(r["end_s"], 1)
            lines.append(f"{joint:<8} {name:<6} {n(r['start_s'], 1):>9} {end:>8} "
                         f"{n(r['xi_max_deg']):>13} {n(r['xi_rmse_deg']):>14} "
                         f"{n(r.get('tp_max_nm'), 3):>12} {n(r.get('tp_rmse_nm'), 3):>13}")
    return "\n".join(lines)
