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
