"""Exit codes of every ``rtctl`` command, in one place.

* :data:`OK` (0): done; a command accepted by the daemon.
* :data:`FAILED` (1): the daemon refused a command or could not be reached; host-send got no reply;
  the daemon's loop did not start or died.
* :data:`USAGE` (2): bad input: a config key out of range, a bad argument, a file that cannot be
  read. Nothing was run on the rig.
* :data:`ABORTED` (3): the rig ran and the procedure stopped short: a calibration aborted (a fault,
  a leg out of its window, the time bound, a too uncertain result), or the daemon latched a fault on
  its way out (a second signal, no park within ``service.shutdown_timeout_s``).
* 130: interrupted (Ctrl-C).
* 141: the reader of standard output went away (``rtctl status --json | head``): 128 + SIGPIPE, as
  a shell pipeline's program killed by it; no traceback.
"""

from __future__ import annotations

__all__ = ["OK", "FAILED", "USAGE", "ABORTED", "INTERRUPTED", "BROKEN_PIPE"]

OK = 0
FAILED = 1
USAGE = 2
ABORTED = 3
INTERRUPTED = 130
BROKEN_PIPE = 141
