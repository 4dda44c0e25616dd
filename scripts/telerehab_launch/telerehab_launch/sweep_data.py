"""A sweep as data: every run's record (telerehab_launch.sweep_runs) as one line of a JSON
Lines file, a CSV of the same with one column per joint metric, and the printed table.

    DIR/sweep.jsonl   one JSON object per run, in the grid's order: ``grid`` (parameter ->
                      value, the first parameter first), the metrics.json fields
                      (scenario, case, controller, strategy, mode, seed, duration_s,
                      joints), ``engine``, ``stable`` and ``reason``
    DIR/sweep.csv     the same, flat: the grid values, stable, reason, ..., then
                      JOINT.FIELD per joint metric
    DIR/sweep.txt     the table the sweep printed (Markdown for a two-parameter map)

``read_sweep`` reads the JSON Lines file back to the rows the sweep had, so ``telerehab
map`` draws the sweep's own map from it without running anything. Floats are written as
Python's shortest round-trip repr, so every value reads back to the same bits.

While the sweep runs, :func:`sweep_log` (an outdir.RowLog) appends each row to DIR/sweep.jsonl as it finishes,
marked ``"partial": true``; the finished sweep rewrites the file in the grid's order
without the mark (and writes the CSV and the table). So an interrupted sweep (Ctrl-C, a
kill, a lost machine) leaves its finished rows, marked partial, and ``telerehab sweep ...
--resume`` (the same command) runs only the points still missing (:func:`read_partial`).
"""
from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path

from .outdir import PARTIAL, RowLog, read_rows
from .sweep import SweepRow, row_of

__all__ = ["JSONL", "CSV", "TABLE", "SWEEP_OUTPUT", "PARTIAL", "write_sweep", "read_sweep",
           "read_partial", "sweep_log", "SweepFileError"]

JSONL, CSV, TABLE = "sweep.jsonl", "sweep.csv", "sweep.txt"
# what a sweep writes into its --out folder (outdir.claim_folder): its files, the graph
# engine's runs/ and the default map
SWEEP_OUTPUT = frozenset({JSONL, CSV, TABLE, "runs", "sweep.png"})
_HEAD = ("scenario", "case", "controller", "strategy", "mode", "seed", "duration_s",
         "engine", "stable", "reason")


class SweepFileError(ValueError):
    """A sweep file that cannot be read (the message is one line, naming file and line)."""


def _clean(x):
    """JSON has no NaN or infinity: they are written as null, as metrics.json does."""
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    return x


def write_sweep(out, rows: list[SweepRow], table: str) -> dict[str, Path]:
    """Write the three files of ``rows`` (each with its record) and the printed ``table``
    into the folder ``out``; returns their paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    records = [_clean({k: v for k, v in r.record.items() if k != PARTIAL}) for r in rows]
    paths = {"jsonl": out / JSONL, "csv": out / CSV, "table": out / TABLE}
    whole = out / (JSONL + ".tmp")           # the partial rows stay until the whole is in
    whole.write_text("".join(json.dumps(r, ensure_ascii=False) + "\n" for r in records))
    os.replace(whole, paths["jsonl"])
    grid = list(records[0]["grid"]) if records else []
    metric_cols = list(dict.fromkeys(f"{j['name']}.{k}" for r in records for j in r["joints"]
                                     for k in j if k != "name"))
    with paths["csv"].open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(grid + list(_HEAD) + metric_cols)
        for r in records:
            joint = {f"{j['name']}.{k}": v for j in r["joints"] for k, v in j.items()
                     if k != "name"}
            writer.writerow([r["grid"][g] for g in grid] + [r.get(k) for k in _HEAD]
                            + ["" if joint.get(c) is None else joint[c] for c in metric_cols])
    paths["table"].write_text(table + "\n")
    return paths


def read_sweep(path) -> tuple[list[str], list[SweepRow]]:
    """The parameters (the grid's, in order) and the rows of a sweep's JSON Lines file (or
    of the folder holding it)."""
    path = Path(path)
    if path.is_dir():
        path = path / JSONL
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise SweepFileError(f"{path}: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise SweepFileError(f"{path}: not a sweep file (not UTF-8 text: byte "
                             f"{exc.object[exc.start]:#04x} at offset {exc.start})") from None
    rows, axes = [], None
    for number, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
            names = list(record["grid"])
            if axes is None:
                axes = names
            elif names != axes:
                raise SweepFileError(f"{path}:{number}: grid {names} is not the file's "
                                     f"{axes}")
            rows.append(row_of(record, axes))
        except (json.JSONDecodeError, KeyError, TypeError, AttributeError, IndexError) as exc:
            what = exc.msg if isinstance(exc, json.JSONDecodeError) else f"missing {exc}"
            raise SweepFileError(f"{path}:{number}: not a sweep record ({what})") from None
    if not rows:
        raise SweepFileError(f"{path}: no sweep records")
    return axes, rows



def read_partial(out) -> list[SweepRow]:
    """The rows of the interrupted sweep in the folder ``out`` (for --resume); OutputError
    when there is none or it finished."""
    records = read_rows(Path(out) / JSONL, "sweep")
    axes = list(records[0].get("grid", {})) if records else []
    try:
        return [row_of(r, axes) for r in records]
    except (KeyError, TypeError, AttributeError, IndexError) as exc:
        raise SweepFileError(f"--resume: {Path(out) / JSONL}: not a sweep record "
                             f"(missing {exc})") from None


def sweep_log(out, keep: bool = False) -> RowLog:
    """DIR/sweep.jsonl of a running sweep (outdir.RowLog): a row's record as it finishes."""
    return RowLog(Path(out) / JSONL, keep, clean=_clean)
