"""schemathesis: requests generated from the panel's OpenAPI spec never get a 5xx."""

import re

import schemathesis
from schemathesis import GenerationMode
from hypothesis import HealthCheck, given, settings
from hypothesis.errors import Unsatisfiable
import pytest

from panel_util import start_panel, wait_for
from server.runtime.procs import stop_all

pytestmark = [pytest.mark.process, pytest.mark.bus]  # the panel stack, and a panel of its own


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


def test_an_exposed_panel_gives_no_server_errors_with_or_without_its_token(stack):
    log = stack.logs / "panel-schema-exposed.log"
    proc, port = start_panel(stack.router, stack.logs / "data-schema-exposed", log, "--host", "0.0.0.0")
    try:
        token = wait_for(lambda: re.search(r"Bearer (\S+)'", log.read_text()), 30, "the printed token").group(1)
        url = f"http://127.0.0.1:{port}"
        schema = schemathesis.openapi.from_url(url + "/api/v1/openapi.json")
        ops = [r.ok() for r in schema.exclude(path_regex="/events$").get_all_operations()]
        seen: dict[tuple, int] = {}
        for op, headers in [(op, h) for op in ops for h in ({}, {"Authorization": f"Bearer {token}"})]:
            @given(case=op.as_strategy(GenerationMode.POSITIVE))
            @settings(max_examples=5, deadline=None, database=None, suppress_health_check=list(HealthCheck))
            def check(case):  # run at once below, in this iteration: the headers it reads are this one's
                r = case.call(base_url=url, headers=headers, timeout=60)  # noqa: B023
                seen[(bool(headers), r.status_code)] = seen.get((bool(headers), r.status_code), 0) + 1  # noqa: B023
                assert r.status_code < 500, (case.method, case.formatted_path, r.text[:500])

            check()
        assert seen.get((False, 401)) and any(s < 400 for (auth, s) in seen if auth), seen
    finally:
        stop_all([proc])
