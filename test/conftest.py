import os

from hypothesis import HealthCheck, settings

# Property-based tests (test_fuzz.py): each test gives its own max_examples; the profile fixes the
# rest. "ci" (default) is derandomised (the same examples every run: no flaky CI), without a
# deadline (a loaded 2-core machine) and without an example database in the work tree; "dev"
# explores new examples each run and keeps the failures it finds. HYPOTHESIS_PROFILE=dev to use it.
settings.register_profile(
    "ci", deadline=None, derandomize=True, database=None, print_blob=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
settings.register_profile(
    "dev", deadline=None, print_blob=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))
