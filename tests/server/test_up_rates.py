"""The virtual-crash rates `navren up` prints, on hand-computed cases."""

from server.cli.up import crash_rates


def test_rates_per_1000_steps_and_per_100_m():
    assert crash_rates({"virtual_crashes": 29, "steps": 8000, "distance_m": 1838.9}) == \
        "3.6 per 1000 steps, 1.6 per 100 m"
    assert crash_rates({"virtual_crashes": 3, "steps": 200, "distance_m": 50.0}) == \
        "15.0 per 1000 steps, 6.0 per 100 m"


def test_no_distance_flown_gives_no_rate_per_metre():
    assert crash_rates({"virtual_crashes": 2, "steps": 10, "distance_m": 0.0}) == "200.0 per 1000 steps, - per 100 m"
