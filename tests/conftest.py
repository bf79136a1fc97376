"""Suite-wide test settings.

The suite runs on a 2-core machine shared with other work, so hypothesis' per-example deadline
(a wall-clock limit) would make CI flaky; it is switched off for every test. Speed is measured by
``rtctl bench``, not by tests.
"""

from hypothesis import HealthCheck, settings

settings.register_profile(
    "rtctl", deadline=None, print_blob=True, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile("rtctl")
