"""The laws' one source, run compiled or interpreted. No ROS imports.

A law's per-sample arithmetic is written once, as plain Python functions on floats and on
indexable float vectors (index, ``len``, item assignment; no numpy call inside), decorated
with :func:`kernel`. With numba installed those functions are compiled (nopython mode,
cached on disk, :func:`_cache_dir`) the first time a law object is built; otherwise, or
with ``TELEREHAB_LAWS=interpreted`` in the environment, the very same functions run as
Python. The state a law keeps between calls is a :func:`vector`: a float64 numpy array
for the compiled form, a Python list for the interpreted one (indexing a list is what
CPython does fastest; numpy's scalar indexing would make the interpreted form slower than
it was before compiling).

The two forms give the same floating-point operations in the same order: numba's default
(no ``fastmath``) contracts no multiply-add and calls the C library's ``sin``, ``cos``,
``exp`` and ``tanh``, as CPython's ``math`` does. tests/unit/test_compiled_laws.py checks
the traces bit for bit.
"""
from __future__ import annotations

import hashlib
import importlib.util
import os
import pathlib
import sys
import time
from typing import Callable, Iterable, Sequence

import numpy as np

__all__ = ["MODE_ENV", "kernel", "vector", "matrix", "arg", "layout", "pack", "is_compiled",
           "prepare", "status"]

MODE_ENV = "TELEREHAB_LAWS"
_MODES = ("compiled", "interpreted")


_LAW_PACKAGES = ("telerehab_common", "telerehab_plant", "telerehab_control", "telerehab_channel")


def _cache_dir() -> str:
    """numba's cache of the compiled laws: one folder per version of the law sources (a
    hash of the text of the modules that hold kernels), under $XDG_CACHE_HOME/telerehab (~/.cache). numba keys its cache
    by file and modification time and unpickles the old index before it compares them, so
    an index written by an older source can name a class that is gone; a folder per
    source version never meets one."""
    digest = hashlib.sha256()
    for name in _LAW_PACKAGES:
        spec = importlib.util.find_spec(name)
        for folder in (spec.submodule_search_locations or []) if spec else []:
            for path in sorted(pathlib.Path(folder).rglob("*.py")):
                text = path.read_bytes()
                if b"@kernel" in text:        # the modules of the laws (and this one)
                    digest.update(str(path.relative_to(folder)).encode() + b"\0" + text)
    home = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(home, "telerehab", "numba", digest.hexdigest()[:16])


def _choose() -> tuple[bool, str]:
    """(compile?, why) from the environment and what is installed."""
    mode = os.environ.get(MODE_ENV, "compiled").strip().lower() or "compiled"
    if mode not in _MODES:
        raise SystemExit(f"telerehab: error: {MODE_ENV}={mode!r}: choose from "
                         f"{', '.join(_MODES)}")
    if mode == "interpreted":
        return False, f"the laws run interpreted ({MODE_ENV}=interpreted)"
    os.environ.setdefault("NUMBA_CACHE_DIR", _cache_dir())
    try:
        import numba  # noqa: F401
    except ImportError as exc:
        return False, (f"the laws run interpreted: numba is not importable ({exc}); "
                       "results are the same, slower")
    return True, f"the laws run compiled (numba {numba.__version__})"


_COMPILED, _WHY = _choose()
# no cache for this version of the law sources yet: this process compiles them
_FRESH_CACHE = _COMPILED and not os.path.isdir(os.environ.get("NUMBA_CACHE_DIR", ""))
_KERNELS: list = []


def is_compiled() -> bool:
    return _COMPILED


def status() -> str:
    """One line: which form the laws run in, and why."""
    return _WHY


def kernel(fn: Callable) -> Callable:
    """A law function of the one source: compiled with numba (nopython, no fastmath,
    on-disk cache) when the laws run compiled, the Python function itself otherwise."""
    if not _COMPILED:
        return fn
    import numba
    compiled = numba.njit(cache=True, nogil=True)(fn)
    _KERNELS.append(compiled)
    return compiled


def vector(values: Iterable[float] | int) -> Sequence[float]:
    """A law's state or work vector: n zeros (an int) or these values, as float64 numpy
    array when compiled and as a list of floats when interpreted."""
    if isinstance(values, (int, np.integer)):
        values = [0.0] * int(values)
    if _COMPILED:
        return np.array(values, dtype=np.float64)
    return [float(x) for x in np.asarray(values, dtype=float).ravel().tolist()]


def matrix(rows: int, n: int):
    """``rows`` work vectors of n zeros: a float64 2-d array when compiled (a row is a view),
    a list of lists when interpreted; ``m[r][i]`` in both."""
    if _COMPILED:
        return np.zeros((rows, n))
    return [[0.0] * n for _ in range(rows)]


def layout(fields: type, **sizes: int):
    """(offsets, size) of a law's constant vector: ``fields`` is a NamedTuple class whose
    fields name its entries, each one float unless ``sizes`` gives it more (a per-joint
    block, another law's block); ``offsets`` is an instance of it holding each entry's
    index. A kernel reads ``c[L.coupling]`` or ``c[L.patient_k + i]``: numba folds the
    index of a global NamedTuple of ints to a constant, and one float64 array crosses the
    boundary of a compiled call in ~0.2 us, where a NamedTuple of 20 floats or of arrays
    takes ~3 us."""
    offsets, at = [], 0
    for name in fields._fields:
        offsets.append(at)
        at += sizes.get(name, 1)
    return fields(*offsets), at


def pack(offsets, size: int, **values) -> Sequence[float]:
    """A constant vector of the layout (offsets, size): each named entry a float or a
    sequence (its block); entries not given are zero."""
    out = [0.0] * size
    ends = dict(zip(offsets._fields, [*offsets[1:], size]))
    for name, value in values.items():
        at = getattr(offsets, name)
        if np.size(value) > ends[name] - at:
            raise ValueError(f"{type(offsets).__name__}.{name}: {np.size(value)} values for a "
                             f"block of {ends[name] - at}")
        if isinstance(value, (int, float, np.integer, np.floating)):
            out[at] = float(value)
        else:
            for i, x in enumerate(np.asarray(value, dtype=float).ravel().tolist()):
                out[at + i] = x
    return vector(out)


_FLOAT64 = np.dtype(np.float64)


def arg(values) -> Sequence[float]:
    """A per-sample input handed to a kernel (a measurement, a command): a float64 array
    (no copy when it is one) when compiled, a list of floats when interpreted."""
    if _COMPILED:
        if (values.__class__ is np.ndarray and values.dtype is _FLOAT64
                and values.flags.c_contiguous):
            return values                   # the common case, without a numpy call
        return np.ascontiguousarray(values, dtype=np.float64)
    if isinstance(values, list):
        return values
    return np.asarray(values, dtype=float).tolist()


def prepare(what: str, calls: Iterable[tuple[Callable, tuple]]) -> None:
    """Compile (or load from numba's cache) the kernels a law object (``what``) will call
    each sample, by calling each once on scratch arguments: a realtime loop never compiles
    inside its loop. In a process that found no cache for this version of the law sources
    (a fresh clone, or the first run after a change), one line per law object says what it
    compiles and how long that took."""
    calls = list(calls)
    if not _COMPILED or not calls:
        return
    t0 = time.perf_counter()
    for fn, args in calls:
        fn(*args)
    took = time.perf_counter() - t0
    if _FRESH_CACHE and took >= 0.05:
        print(f"telerehab: compiled the laws of {what} with numba in "
              f"{took:.1f} s (first run since they changed; cached for "
              "the next runs)", file=sys.stderr, flush=True)
