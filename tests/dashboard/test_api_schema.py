"""Every route of the served dashboard against its own OpenAPI document, by an outside client.

Schemathesis reads ``/openapi.json`` from the real server (uvicorn, in its own process, with a
recorded trial in its directory) and sends each route generated requests, valid and invalid:
no answer may be a server error, and every answer must be one the document declares, with
the declared content type and schema.
"""

from __future__ import annotations

import pytest

schemathesis = pytest.importorskip("schemathesis")
from hypothesis import HealthCheck, settings  # noqa: E402 - after the optional import

from nao_lab.cli import main  # noqa: E402
from nao_lab.dashboard.server import DashboardServer  # noqa: E402


@pytest.fixture(scope="module")
def api_schema(tmp_path_factory):
    trials = tmp_path_factory.mktemp("trials")
    assert main(["run-trial", "--fast", "--duration", "1", "--output", str(trials), "--json", "--no-dashboard"]) == 0
    server = DashboardServer(port=0, trials_dir=trials)
    server.start()
    try:
        yield schemathesis.openapi.from_url(server.url.rstrip("/") + "/openapi.json")
    finally:
        server.close()


schema = schemathesis.pytest.from_fixture("api_schema")


@schema.parametrize()
@settings(max_examples=25, deadline=None, suppress_health_check=list(HealthCheck))
def test_every_route_answers_as_its_openapi_document_says(case):
    case.call_and_validate()
