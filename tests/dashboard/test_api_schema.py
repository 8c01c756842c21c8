"""Every route of the served dashboard against its own OpenAPI document, by an outside client.

Schemathesis reads ``/openapi.json`` from the real server (uvicorn, in its own process, with a
recorded trial in its directory) and sends each route generated requests, valid and invalid:
no answer may be a server error, and every answer must be one the document declares, with
the declared content type and schema.

The routes are driven through schemathesis' own API and hypothesis, not its pytest plugin:
the plugin reaches into pytest's internals and breaks between pytest releases the pins allow.
"""

from __future__ import annotations

import pytest

schemathesis = pytest.importorskip("schemathesis")
from hypothesis import HealthCheck, given, settings  # noqa: E402 - after the optional import

from nao_lab.cli import main  # noqa: E402
from nao_lab.dashboard.server import DashboardServer  # noqa: E402

EXAMPLES_PER_ROUTE = 25


#: slow (a trial through a browser, an emulator, a physics robot or a recording): .ci/run runs it after the default suite
pytestmark = pytest.mark.slow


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


def _check_route(operation) -> None:
    @given(case=operation.as_strategy())
    @settings(max_examples=EXAMPLES_PER_ROUTE, deadline=None, suppress_health_check=list(HealthCheck), database=None)
    def answers_as_documented(case):
        case.call_and_validate()

    answers_as_documented()


def test_every_route_answers_as_its_openapi_document_says(api_schema):
    operations = [result.ok() for result in api_schema.get_all_operations()]
    labels = [operation.label for operation in operations]
    assert "POST /api/estop" in labels and "GET /api/state" in labels, labels  # the document is the served one
    failures = {}
    for operation in operations:
        try:
            _check_route(operation)
        except Exception as error:  # every route is tried; all that fail are named together
            failures[operation.label] = f"{type(error).__name__}: {error}"
    assert not failures, "\n".join(f"{label}: {why}" for label, why in failures.items())
