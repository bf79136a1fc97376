"""Compile the 1 kHz kernels into numba's on-disk cache once, before the suite (``make test``).

On a fresh clone every process that builds an executive would otherwise compile them itself (about
25 s of one core each): the two test workers, and each daemon, bridge emulator and ``rtctl`` a test
starts before the cache exists. Here the simulated rig engages and holds for a second in virtual
time, which compiles the executive's, the controller's, the motion generator's and the plant's
kernels, and the host adapters' FK solver; the processes after it load them (about 1 s).
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
from executive_rig import Rig  # noqa: E402

from rtctl.executive.states import State  # noqa: E402
from rtctl.model.platform import fk_solver  # noqa: E402


def main() -> int:
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        rig = Rig(Path(tmp))
        rig.engage()
        rig.run(0.5)
        rig.ex.request("park")
        rig.run(5.0, until=lambda ex: ex.state is State.IDLE)
        rig.close()
        # the host adapters' leg lengths -> pose (template actuator space, Moog LENGTH_MODE)
        fk_solver(rig.platform, rig.cfg)(tuple(rig.platform.inverse_kinematics(np.zeros(6))))
    print(f"warm_kernels: numba cache ready in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
