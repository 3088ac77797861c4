"""Schemathesis against the OpenAPI document of a real `jointguard serve`, with and without
the token: no 500s, every status code documented, every response matching its schema.

Stateless checks with a bounded number of examples per operation, so the suite stays quick.
"""

from __future__ import annotations

import httpx
import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    response_schema_conformance,
    status_code_conformance,
)

from app.testing import ServerProcess

pytestmark = pytest.mark.slow

TOKEN = "fuzz-token"
CHECKS = [
    schemathesis.checks.not_a_server_error,
    status_code_conformance,
    content_type_conformance,
    response_schema_conformance,
]


@pytest.fixture(scope="module")
def server():
    with ServerProcess(
        "--headless", "--fast", "--policy", "monitor", env={"JOINTGUARD_TOKEN": TOKEN}
    ) as srv:
        yield srv


@pytest.fixture(scope="module")
def api_schema(server):
    return schemathesis.openapi.from_url(server.url + "/openapi.json")


SETTINGS = settings(
    max_examples=12,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=list(HealthCheck),
)


def _operations(api_schema):
    # Schemathesis' own pytest plugin (lazy fixture loading) does not run on this pytest, so
    # its operations are driven through Hypothesis directly: the same strategies and checks.
    ops = [result.ok() for result in api_schema.get_all_operations()]
    assert len(ops) >= 8
    return ops


def _fuzz(operation, run) -> None:
    @given(case=operation.as_strategy())
    @SETTINGS
    def check(case):
        run(case)

    check()


def test_with_token(api_schema, server):
    def run(case):
        auth = {"Authorization": f"Bearer {TOKEN}", "X-Jointguard-Token": TOKEN}
        case.call_and_validate(base_url=server.url, headers=auth, checks=CHECKS)

    for op in _operations(api_schema):
        _fuzz(op, run)


def test_without_token(api_schema, server):
    def run(case):
        # Schemathesis fills the declared security schemes with made-up tokens; this run
        # is the one without any (wrong tokens are slowed down on purpose).
        if case.headers:
            for name in ("Authorization", "X-Jointguard-Token"):
                case.headers.pop(name, None)
        response = case.call_and_validate(base_url=server.url, checks=CHECKS)
        if case.method.upper() in ("POST", "PUT", "DELETE", "PATCH"):
            assert response.status_code in (401, 422), response.text

    for op in _operations(api_schema):
        _fuzz(op, run)


def test_the_loop_survived(server):
    health = httpx.get(server.url + "/api/health", timeout=10).json()
    assert health["status"] == "ok" and health["errors"] == 0
