"""``telerehab laws``: compile (or load from numba's cache) every law kernel the scenarios
use, build the cores' extension modules (telerehab_common.cores_compiled) that are not
built from their current source, and say which form both run in. The bootstrap runs it
once so that a fresh clone's first run does not compile; later, a change of a law's
source recompiles on the next run (a progress bar while it does), and a changed core
runs as Python until this command runs again."""
from __future__ import annotations

import time

__all__ = ["prepare_all", "notice"]


def prepare_all() -> list[str]:
    """Build one law object of each kind (both testbeds, both controllers, the synthesis),
    which compiles their kernels; returns what was built."""
    from telerehab_common.spec import resolve
    from telerehab_control.config import CONTROLLER_PARAMS, SYNTHESIS_PARAMS, build_controller, build_synthesis
    from telerehab_plant.config import PLANT_NODE_PARAMS, build_master_plant, build_slave_plant

    from .scenario import load
    from .simulate import section

    built = []
    for name in ("qube-tele", "exo-tele"):
        sc = load(name)
        pm = section(sc, "master_plant", PLANT_NODE_PARAMS)
        build_master_plant(pm)
        build_slave_plant(section(sc, "slave_plant", PLANT_NODE_PARAMS), 0)
        cv = section(sc, "master_controller", CONTROLLER_PARAMS)
        for controller in ("arii", "rbfnn"):
            build_controller(resolve(CONTROLLER_PARAMS, {**cv, "controller": controller},
                                     "master_controller"))
        build_synthesis(section(sc, "synthesis", SYNTHESIS_PARAMS))
        built.append(name)
    return built


def notice() -> str | None:
    """The one line a run prints when its laws or its cores run as Python (None when both
    run compiled)."""
    from telerehab_common import compiled, cores_compiled
    done = cores_compiled.compiled_modules()
    if compiled.is_compiled() and len(done) == len(cores_compiled.CORE_MODULES):
        return None
    return f"telerehab: {compiled.status()}; {cores_compiled.status(done)}"


def main() -> int:
    from telerehab_common import compiled, cores_compiled
    t0 = time.perf_counter()
    built = prepare_all()
    failed = "" if cores_compiled.disabled() else cores_compiled.build()
    if failed:
        print(f"the cores could not be compiled ({failed}): they run as Python")
    print(f"{compiled.status()}; laws of {', '.join(built)} ready in "
          f"{time.perf_counter() - t0:.1f} s; {cores_compiled.status()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
