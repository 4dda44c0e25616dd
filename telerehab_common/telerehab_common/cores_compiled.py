"""The cores compiled from their one source: the per-sample plumbing around the laws (the
cores' sequencing, the channel's streams, the sample grid, the in-process engine's loop)
compiled unchanged with Cython into extension modules, loaded in place of the .py only
while the .py is byte for byte the one they were built from. No ROS; stdlib only at import.

``telerehab laws`` (the bootstrap's last stage) builds them into
``$XDG_CACHE_HOME/telerehab/cores/<python tag>/``, one file per module and source hash;
the venv's ``telerehab_cores.pth`` (the bootstrap writes it) installs the finder
(:func:`install`) when Python starts. A changed source, a missing build (no Cython or no C
compiler), no finder (another install), ``TELEREHAB_LAWS=interpreted`` (laws and cores)
or ``TELEREHAB_CORES=python`` (the cores only) runs the .py:
the same code, slower (:func:`status` says which). docs/design.md "The cores compiled".
"""
from __future__ import annotations

import importlib.machinery
import os
import sys
from pathlib import Path        # (the editable installs' finders have imported it already)

__all__ = ["CORE_MODULES", "install", "status", "build", "compiled_modules", "disabled",
           "cache_dir"]

CORE_MODULES = (
    "telerehab_common.core", "telerehab_common.timing",
    "telerehab_channel.channel_core", "telerehab_channel.laws.stream",
    "telerehab_channel.laws.line", "telerehab_channel.laws.join",
    "telerehab_channel.laws.stats", "telerehab_channel.laws.delay",
    "telerehab_channel.laws.loss",
    "telerehab_control.controller_core", "telerehab_control.synthesis_core",
    "telerehab_control.reference_core",
    "telerehab_plant.plant_core", "telerehab_plant.therapist_core",
    "telerehab_eval.evaluator_core",
    "telerehab_launch.bilateral_sim", "telerehab_launch.simulate",
)
_SUFFIX = importlib.machinery.EXTENSION_SUFFIXES[0]


def disabled() -> str:
    """Why the cores run as Python whatever is built ('' when they may run compiled)."""
    if os.environ.get("TELEREHAB_LAWS", "").strip().lower() == "interpreted":
        return "TELEREHAB_LAWS=interpreted"
    if os.environ.get("TELEREHAB_CORES", "").strip().lower() == "python":
        return "TELEREHAB_CORES=python"
    return ""


def cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "telerehab" / "cores" / sys.implementation.cache_tag


def _built(name: str, source: bytes) -> Path:
    """Where the extension module of ``name`` built from ``source`` is (or would be)."""
    import hashlib
    return cache_dir() / f"{name}-{hashlib.sha256(source).hexdigest()[:16]}{_SUFFIX}"


def _source_spec(name: str, path, target=None, skip=None):
    """The spec the other finders give ``name`` (a .py, wherever an install put it)."""
    for finder in sys.meta_path:
        if finder is skip or isinstance(finder, _Finder) or not hasattr(finder, "find_spec"):
            continue
        spec = finder.find_spec(name, path, target)
        if spec is not None:
            return spec
    return None


class _Finder:
    """A core module from its extension module when one was built from its current .py."""

    def find_spec(self, name, path, target=None):
        if name not in CORE_MODULES:
            return None
        spec = _source_spec(name, path, target)
        if spec is None or not (spec.origin or "").endswith(".py"):
            return spec
        built = _built(name, Path(spec.origin).read_bytes())
        if not built.is_file():
            return spec                 # changed since the build, or never built: the .py
        loader = importlib.machinery.ExtensionFileLoader(name, str(built))
        spec = importlib.machinery.ModuleSpec(name, loader, origin=str(built))
        spec.has_location = True        # (its __file__)
        return spec


def install() -> None:
    """Put the finder first on sys.meta_path (once), unless the cores are to run as Python."""
    if disabled() or any(isinstance(f, _Finder) for f in sys.meta_path):
        return
    sys.meta_path.insert(0, _Finder())


def _sources() -> dict[str, Path]:
    """Each core module's .py, found without importing it (its parent packages are)."""
    import importlib
    out = {}
    for name in CORE_MODULES:
        parent = importlib.import_module(name.rpartition(".")[0])
        spec = _source_spec(name, getattr(parent, "__path__", None))
        if spec is not None and (spec.origin or "").endswith(".py"):
            out[name] = Path(spec.origin)
    return out


def compiled_modules() -> list[str]:
    """The core modules that an import now takes from their extension modules."""
    if disabled():
        return []
    return [n for n, src in _sources().items() if _built(n, src.read_bytes()).is_file()]


def status(done: list[str] | None = None) -> str:
    """One line: the cores compiled, or why (some of) them run as Python (``done``: what
    :func:`compiled_modules` returned, when the caller has it)."""
    if disabled():
        return f"the cores run as Python ({disabled()})"
    total, done = len(CORE_MODULES), len(compiled_modules() if done is None else done)
    if done == total:
        return f"the cores run compiled (Cython, {total} modules)"
    return (f"the cores run as Python: {total - done} of {total} modules not built from "
            "their current source (`telerehab laws` builds them)")


def _build_one(name: str, source: str, dest: str) -> tuple[str, float, str]:
    """Compile one module (in a worker process); (name, seconds, error or '')."""
    import shutil
    import tempfile
    import time
    t0 = time.perf_counter()
    try:
        from Cython.Build import cythonize
        from setuptools import Distribution, Extension
        from setuptools.command.build_ext import build_ext
        with tempfile.TemporaryDirectory() as tmp:
            ext = cythonize([Extension(name, [source])], language_level=3, quiet=True,
                            build_dir=tmp, compiler_directives={"binding": True})
            cmd = build_ext(Distribution({"ext_modules": ext}))
            cmd.build_lib, cmd.build_temp = os.path.join(tmp, "lib"), os.path.join(tmp, "tmp")
            cmd.ensure_finalized()
            cmd.run()
            (out,) = cmd.get_outputs()
            Path(dest).parent.mkdir(parents=True, exist_ok=True)
            part = f"{dest}.{os.getpid()}.part"       # then renamed: never a half file
            shutil.copyfile(out, part)
            os.replace(part, dest)
        for old in Path(dest).parent.glob(f"{name}-*{_SUFFIX}"):   # builds of older sources
            if str(old) != dest:
                old.unlink(missing_ok=True)
    except Exception as exc:            # no Cython, no compiler, a build error: its line
        lines = str(exc).strip().splitlines() or [type(exc).__name__]
        return name, time.perf_counter() - t0, f"{type(exc).__name__}: {lines[-1]}"
    return name, time.perf_counter() - t0, ""


def build(jobs: int = 2, say=print, names=CORE_MODULES) -> str:
    """Build the extension module of each of ``names`` whose current source has none (one
    line per module as it is done); returns '' or the first failure's line."""
    from concurrent.futures import ProcessPoolExecutor
    todo = {n: src for n, src in _sources().items()
            if n in names and not _built(n, src.read_bytes()).is_file()}
    if not todo:
        return ""
    say(f"compiling {len(todo)} core modules with Cython ({jobs} at a time)")
    failed = ""
    with ProcessPoolExecutor(max_workers=max(1, jobs)) as pool:
        futures = [pool.submit(_build_one, n, str(src), str(_built(n, src.read_bytes())))
                   for n, src in todo.items()]
        for i, f in enumerate(futures, 1):
            name, seconds, error = f.result()
            say(f"  [{i}/{len(todo)}] {name}: " + (f"FAILED: {error}" if error
                                                    else f"{seconds:.1f} s"))
            failed = failed or (f"{name}: {error}" if error else "")
    return failed
