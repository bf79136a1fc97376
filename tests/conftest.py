"""Suite-wide test settings.

The suite runs on a 2-core machine shared with other work, so hypothesis' per-example deadline
(a wall-clock limit) would make CI flaky; it is switched off for every test. Speed is measured by
``rtctl bench``, not by tests.

Hypothesis draws the same examples on every run (``derandomize``): CI on a clean clone gives the
same verdict for the same commit. To explore new examples locally, run with
``HYPOTHESIS_PROFILE=explore`` (random draws; 400 where a test does not set its own count);
add what it finds as ``@example``.
"""

import os

from hypothesis import HealthCheck, settings

settings.register_profile(
    "rtctl", deadline=None, print_blob=True, suppress_health_check=[HealthCheck.too_slow], derandomize=True
)
settings.register_profile(
    "explore", deadline=None, print_blob=True, suppress_health_check=[HealthCheck.too_slow], max_examples=400
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "rtctl"))


# ---- the two kinds of test, for `make test`'s parallel run (docs/testing.md) -----------------------
#: The tests that need the machine's cores to themselves: a loop pinned to CPU 0 at SCHED_FIFO with a
#: bridge emulator or the firmware on CPU 1 (the HIL runs), or a jitter measurement. Two of them at
#: once would take each other's CPU, so they form one pytest-xdist group ("realtime"), handed out
#: first, run one after the other on one worker while the other workers take the rest. A file named
#: here with None: every test of it; with a tuple: the tests whose node id holds one of the strings.
REALTIME: dict[str, tuple[str, ...] | None] = {
    "test_bridge_e2e.py": None,
    "test_calibration_bridges.py": None,
    "test_bridge_faults.py": None,
    "test_bridge_watchdog_hil.py": None,
    "test_bridge_power_hil.py": None,
    "test_driver_contract.py": None,
    "test_executive_jitter.py": None,
    "test_hil_timing.py": None,
    "test_tracking_realtime.py": None,
    "test_dashboard_browser.py": ("[can]",),
    "test_bridge_cli.py": ("test_injected_crash", "test_wire_fault_under_rtctl_run", "test_a_wire_fault_on_signal"),
}


def is_realtime(item) -> bool:
    which = REALTIME.get(item.path.name, ())
    return which is None or any(w in item.nodeid for w in which)


def pytest_configure(config) -> None:
    config.addinivalue_line("markers", "realtime: needs the cores to itself; one at a time (conftest.py)")


def _tryfirst(hook):
    """Before the mark plugin's hook, so that ``-m realtime`` / ``-m "not realtime"`` see the marker."""
    import pytest

    return pytest.hookimpl(tryfirst=True)(hook)


@_tryfirst
def pytest_collection_modifyitems(config, items) -> None:
    import pytest

    realtime = []
    for item in items:
        if is_realtime(item):
            item.add_marker(pytest.mark.realtime)
            item.add_marker(pytest.mark.xdist_group("realtime"))
            realtime.append(item)
        else:  # a file on one worker: its module fixtures (a daemon, a batch of processes) run once
            item.add_marker(pytest.mark.xdist_group(item.path.name))
    # the real-time chain is the longest: hand it out first
    items[:] = realtime + [i for i in items if not i.get_closest_marker("realtime")]


#: Niceness of the other workers' tests while the real-time chain runs (make test's xdist run, as
#: root). The chain's loops and emulators run SCHED_FIFO and are not delayed by them, but the work
#: the kernel does for them at normal priority is: a pty's data is pushed to its reader by a
#: kworker, which competed with two busy workers, and the HIL step run over the emulated serial
#: bridge then ended with 1.52 mm of steady surge error against 0.70 mm alone. At 19 the arithmetic
#: takes only the CPU that nothing at the default priority wants.
OTHERS_NICE = 19


def pytest_runtest_setup(item) -> None:
    if not os.environ.get("PYTEST_XDIST_WORKER") or os.geteuid() != 0:
        return   # one process, or without the right to lower a niceness again: leave it
    want = 0 if is_realtime(item) else OTHERS_NICE
    if os.getpriority(os.PRIO_PROCESS, 0) != want:
        os.setpriority(os.PRIO_PROCESS, 0, want)
