import os

from hypothesis import HealthCheck, settings

# CI fuzzes each decoder with a few hundred messages; NAVREN_FUZZ_EXAMPLES=10000 is the full run.
settings.register_profile("navren", max_examples=int(os.environ.get("NAVREN_FUZZ_EXAMPLES", "300")), deadline=None,
                          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
                          database=None, derandomize=not os.environ.get("NAVREN_FUZZ_EXAMPLES"))
settings.load_profile("navren")
