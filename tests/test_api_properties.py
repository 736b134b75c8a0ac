"""Property-based API tests (schemathesis) against the ASGI app: no 5xx, ever."""

import tempfile
from pathlib import Path

import schemathesis
from hypothesis import HealthCheck, settings

from orthodem.service.api.app import create_app
from orthodem.service.settings import Settings

app = create_app(Settings(data_dir=Path(tempfile.mkdtemp(prefix="orthodem-schemathesis-")), max_elements=50_000))
schema = schemathesis.openapi.from_asgi("/openapi.json", app)


@schema.parametrize()
@settings(max_examples=40, deadline=None, suppress_health_check=list(HealthCheck))
def test_no_server_errors(case):
    response = case.call()
    if case.path == "/readyz" and response.status_code == 503:  # no worker beside this app: documented
        assert response.json()["code"] == "no_workers", response.text
        return
    assert response.status_code < 500, response.text
