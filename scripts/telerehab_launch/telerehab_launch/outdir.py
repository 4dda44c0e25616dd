"""The one output-folder rule of ``run``, ``site``, ``sweep`` and ``reproduce``, and the
output-file rule of ``map``, checked before any work starts. No ROS.

A result is never written twice and nothing of anyone else's is written beside it:

* ``--out`` naming a file, or a folder that cannot be created or written, is refused;
* a folder holding anything the command does not write (``ours``: a run's metrics.json,
  bag, ...; a sweep's sweep.jsonl, ...) is refused, naming it, with or without --force;
* a folder holding an earlier output of the command is refused, or with ``force``
  replaced whole (said once); with ``keep`` (a sweep's --resume) it is taken as it is;
* an empty or new folder is taken.

Every refusal is one line (:class:`OutputError`, a ValueError: exit 2).
"""
from __future__ import annotations

import json
import os
import shutil
import sys
from pathlib import Path
from typing import Callable

__all__ = ["OutputError", "claim_folder", "check_png", "PARTIAL", "RowLog", "read_rows"]

PARTIAL = "partial"      # the mark of a row written before its command finished


class OutputError(ValueError):
    """An output folder or file refused before any work (the message is one line)."""


def _say(text: str) -> None:
    print(f"telerehab: {text}", file=sys.stderr, flush=True)


def claim_folder(out: Path, ours: frozenset[str], what: str, force: bool = False,
                 keep: bool = False) -> Path:
    """``out`` as an output folder of ``what`` (run, sweep, reproduce), created, empty
    unless ``keep``; OutputError (one line) when the rule above refuses it."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"--out {out} is a file, not a folder: choose another --out")
    held = sorted(p.name for p in out.iterdir()) if out.is_dir() else []
    foreign = [name for name in held if name not in ours]
    if foreign:
        raise OutputError(f"{out} holds {foreign[0]}, which no {what} writes; not writing "
                          "beside it (choose another --out)")
    if held and not keep:
        if not force:
            raise OutputError(f"{out} holds an earlier output ({', '.join(held)}); a {what} "
                              "folder is never written twice: choose another --out, or "
                              "--force to replace it whole")
        try:
            shutil.rmtree(out)
        except OSError as exc:
            raise OutputError(f"--force: cannot remove {out}: {exc.strerror}") from None
        _say(f"--force: replacing {out} (its earlier output is removed)")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create output folder {out}: {exc.strerror}") from None
    if not os.access(out, os.W_OK | os.X_OK):
        raise OutputError(f"cannot write into output folder {out}: permission denied")
    return out


def check_png(path: Path) -> Path:
    """``path`` as the PNG a command will write (``map --out``, ``sweep --map``): a file
    name ending in .png in a folder that exists and can be written; OutputError else."""
    text = os.fspath(path)
    path = Path(path)
    if text.endswith(os.sep) or path.is_dir():
        raise OutputError(f"{text} is a folder; name the map's PNG file, e.g. "
                          f"{path / 'map.png'}")
    if path.suffix.lower() != ".png":
        raise OutputError(f"{text}: a map is a PNG file; name it {path.name}.png")
    folder = path.parent
    if not folder.is_dir():
        raise OutputError(f"{text}: no folder {folder}")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputError(f"{text}: cannot write into {folder}: permission denied")
    return path


class RowLog:
    """The rows of a running sweep or reproduce, one JSON line each, appended as each row
    finishes and on disk before the next one, marked ``"partial": true`` (the finished
    command rewrites or replaces the file). ``keep``: append to the rows already there
    (--resume). ``clean`` makes a row JSON (NaN -> null)."""

    def __init__(self, path: Path, keep: bool = False,
                 clean: Callable[[dict], dict] = lambda row: row):
        self.path, self.clean = Path(path), clean
        with self.path.open("a" if keep else "w", encoding="utf-8"):
            pass
        self.rows = 0

    def add(self, row: dict) -> None:
        line = json.dumps({**self.clean(row), PARTIAL: True}, ensure_ascii=False) + "\n"
        with self.path.open("a", encoding="utf-8") as f:
            f.write(line)
            f.flush()
            os.fsync(f.fileno())
        self.rows += 1


def read_rows(path: Path, what: str) -> list[dict]:
    """The partial rows a RowLog left in ``path`` (for --resume); OutputError (one line)
    when there is no such file, it cannot be read, or its command finished."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise OutputError(f"--resume: no interrupted {what} here ({path} does not exist)") from None
    except (OSError, UnicodeDecodeError) as exc:
        why = exc.strerror if isinstance(exc, OSError) else "not UTF-8 text"
        raise OutputError(f"--resume: {path}: {why}") from None
    rows = []
    for number, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError as exc:
            raise OutputError(f"--resume: {path}:{number}: not a row ({exc.msg})") from None
        if not isinstance(row, dict) or not row.get(PARTIAL):
            raise OutputError(f"--resume: the {what} in {path.parent} finished; nothing to "
                              "resume (--force to run it again)")
        rows.append(row)
    return rows
