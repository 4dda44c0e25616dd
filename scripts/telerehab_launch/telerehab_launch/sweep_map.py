"""The stability map of a two-parameter sweep as a PNG: one cell per run, the first
parameter up the y axis, the second along x. A stable cell is coloured and labelled by
the metric (xi~_max or TP_RMSE, the largest joint's); an unstable one is grey, hatched and
labelled with the start of its reason. matplotlib's object API and the Agg canvas, as
telerehab_eval.plots (no pyplot state)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import Normalize
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from .sweep import METRICS, SweepRow

__all__ = ["draw_map", "short_reason", "FIGSIZE_IN", "DPI"]

FIGSIZE_IN = (8.0, 6.0)
DPI = 100           # 800 x 600 px
_LABELS = {"xi_max": r"$\tilde{\xi}_{max}$ [deg]", "tp_rmse": r"$TP_{RMSE}$ [N m]"}


def short_reason(reason: str) -> str:
    """A cell-sized reason: ``master fault``, ``slave saturated``, ``joint1 xi_max``, ..."""
    if ":" in reason:
        return reason.split(":", 1)[0].replace(" at t = ", "\nat ")
    words = reason.split()
    if "saturated" in words:
        return f"{words[0]} saturated"
    return " ".join(words[:2]) or "unstable"


def _worst(xs) -> float:
    vals = [x for x in xs if x is not None and math.isfinite(x)]
    return max(vals) if vals else math.nan


def _colour_range(values: np.ndarray, spec: str) -> tuple[float, float]:
    """The colour scale's limits: the values' range, at least ten steps of the printed
    precision wide (a map whose stable runs agree to 1e-9 gets one colour, not a scale
    of 1e-9)."""
    if not values.size:
        return 0.0, 1.0
    low, high = float(values.min()), float(values.max())
    span = 10.0 * 10.0 ** -int(spec.strip(".f"))
    if high - low < span:
        mid = (low + high) / 2.0
        low, high = mid - span / 2.0, mid + span / 2.0
    return low, high


def draw_map(param: str, by: str, rows: list[SweepRow], path, metric: str = "xi_max",
             title: str = "", cmap: str = "viridis", vmin: float | None = None,
             vmax: float | None = None) -> Path:
    """Draw the map of ``rows`` (a sweep over ``param`` x ``by``) into the PNG ``path``:
    the colour scale ``cmap`` (a matplotlib colormap name) from ``vmin`` to ``vmax``
    (default: the stable runs' range)."""
    if cmap not in colormaps:
        raise ValueError(f"unknown colour scale '{cmap}' (a matplotlib colormap name, "
                         "e.g. viridis, magma, cividis)")
    field, label, spec = METRICS[metric]
    values = list(dict.fromkeys(r.value for r in rows))
    columns = list(dict.fromkeys(r.by for r in rows))
    grid = np.full((len(values), len(columns)), math.nan)
    for r in rows:
        if r.stable:
            grid[values.index(r.value), columns.index(r.by)] = _worst(getattr(r, field))
    if any(r.stable for r in rows) and not np.isfinite(grid).any():
        raise ValueError(f"no run of this sweep has {label} (a single-system scenario has "
                         "no telepresence): choose another --metric")
    low, high = _colour_range(grid[np.isfinite(grid)], spec)
    low, high = (low if vmin is None else vmin), (high if vmax is None else vmax)
    if not low < high:
        raise ValueError(f"colour scale bounds {low:g} to {high:g}: the lower must be below "
                         "the upper")
    norm = Normalize(low, high)
    cmap = colormaps[cmap]

    fig = Figure(figsize=FIGSIZE_IN, dpi=DPI, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    image = ax.imshow(np.ma.masked_invalid(grid), origin="lower", cmap=cmap, norm=norm,
                      aspect="auto")
    ax.set_facecolor("white")
    for r in rows:
        i, j = values.index(r.value), columns.index(r.by)
        if r.stable:
            v = grid[i, j]
            shade = cmap(norm(v)) if math.isfinite(v) else (1, 1, 1, 1)
            dark = 0.299 * shade[0] + 0.587 * shade[1] + 0.114 * shade[2] < 0.5
            ax.text(j, i, "–" if math.isnan(v) else format(v, spec), ha="center",
                    va="center", fontsize=10, color="white" if dark else "black")
        else:
            ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, facecolor="0.82",
                                   edgecolor="0.45", hatch="//", linewidth=0.8))
            ax.text(j, i, "✗ " + short_reason(r.reason), ha="center", va="center",
                    fontsize=8, color="darkred",
                    bbox=dict(boxstyle="round,pad=0.2", facecolor="white", alpha=0.85,
                              linewidth=0))
    ax.set_xticks(range(len(columns)), [f"{c:g}" for c in columns])
    ax.set_yticks(range(len(values)), [f"{v:g}" for v in values])
    ax.set_xlabel(by)
    ax.set_ylabel(param)
    stable = sum(r.stable for r in rows)
    ax.set_title(title or f"stability map: {param} x {by} ({stable} of {len(rows)} stable)")
    bar = fig.colorbar(image, ax=ax)
    bar.formatter.set_useOffset(False)
    bar.set_label(f"{_LABELS[metric]} of the stable runs (largest joint)")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=DPI)
    return path
