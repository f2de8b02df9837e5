"""schemathesis: requests generated from the panel's OpenAPI spec never get a 5xx."""

import schemathesis
from schemathesis import GenerationMode
from hypothesis import HealthCheck, given, settings
from hypothesis.errors import Unsatisfiable


def test_generated_requests_get_no_server_errors(stack):
    schema = schemathesis.openapi.from_url(stack.api + "/openapi.json")
    # The event stream never ends by design; the API tests read it.
    ops = [r.ok() for r in schema.exclude(path_regex="/events$").get_all_operations()]
    assert len(ops) >= 14
    seen: dict[int, int] = {}

    for op, mode in [(op, mode) for op in ops for mode in GenerationMode]:  # valid and invalid requests
        @given(case=op.as_strategy(mode))
        @settings(max_examples=8, deadline=None, database=None, suppress_health_check=list(HealthCheck))
        def check(case):
            r = case.call(base_url=stack.url, timeout=60)
            seen[r.status_code] = seen.get(r.status_code, 0) + 1
            assert r.status_code < 500, (case.method, case.formatted_path, r.text[:500])

        try:
            check()
        except Unsatisfiable:
            assert mode is GenerationMode.NEGATIVE  # an operation without inputs has no invalid request
    assert seen.get(404) and sum(seen.values()) >= 2 * len(ops)
    with stack.client() as c:
        assert c.get("/health").json()["ok"]
