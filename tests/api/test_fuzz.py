"""Schemathesis fuzzes the OpenAPI schema (bounded): no input makes the service answer 500,
and every answer fits what the schema documents (status codes, content types, bodies)."""

from __future__ import annotations

import schemathesis
from hypothesis import HealthCheck, settings
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    negative_data_rejection,
    response_schema_conformance,
    status_code_conformance,
)

from handviz.api import create_app

# a small batch limit so generated batches also meet the 413 path
schema = schemathesis.openapi.from_asgi("/openapi.json", create_app(max_batch=50))

CHECKS = [
    not_a_server_error,
    status_code_conformance,
    content_type_conformance,
    response_schema_conformance,
    # bodies that break the schema (wrong types, extra keys, wrong lengths) must be refused
    negative_data_rejection,
]
# Not positive_data_acceptance: a schema-valid pose may still be out of range (a 422 naming it),
# since whether a range applies depends on "clamp".


@schema.parametrize()
@settings(
    max_examples=40,
    deadline=None,
    derandomize=True,  # the same cases every run: a failure here is reproducible
    suppress_health_check=list(HealthCheck),
)
def test_api_never_fails_and_keeps_its_schema(case):
    case.call_and_validate(checks=CHECKS)
