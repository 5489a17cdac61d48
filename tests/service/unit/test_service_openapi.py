"""openapi/openapi.json is the app's current schema, and every route is documented."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from locomotion_service.openapi_export import openapi_text

CHECKED_IN = Path(__file__).resolve().parents[3] / "openapi" / "openapi.json"


@pytest.fixture(scope="module")
def schema() -> dict:
    return json.loads(openapi_text())


def test_checked_in_schema_is_current():
    assert CHECKED_IN.is_file(), "openapi/openapi.json is missing: run `make openapi`"
    assert CHECKED_IN.read_text(encoding="utf-8") == openapi_text(), \
        "openapi/openapi.json is stale: run `make openapi` and commit it"


def _resolve(schema: dict, node: dict) -> dict:
    while "$ref" in node:
        node = schema["components"]["schemas"][node["$ref"].rsplit("/", 1)[-1]]
    return node


def test_every_route_has_a_summary_response_models_and_examples(schema):
    operations = [(path, method, op) for path, item in schema["paths"].items() for method, op in item.items()]
    assert len(operations) >= 16
    for path, method, op in operations:
        where = f"{method.upper()} {path}"
        assert op.get("summary"), f"{where} has no summary"
        successes = {code: r for code, r in op["responses"].items() if code.startswith("2")}
        assert successes, f"{where} documents no success response"
        for code, response in successes.items():
            if code == "204":
                continue
            content = response.get("content")
            assert content, f"{where} {code} has no content"
            for media_type, body in content.items():
                assert body.get("schema"), f"{where} {code} {media_type} has no schema"
                assert "example" in body or "examples" in body, f"{where} {code} {media_type} has no example"
                if media_type == "application/json":
                    model = _resolve(schema, body["schema"])
                    assert model.get("type") == "object" and model.get("title"), f"{where}: no response model"
        for code, response in op["responses"].items():
            if code.startswith(("4", "5")):
                assert list(response["content"]) == ["application/problem+json"], f"{where} {code}"
        if path.startswith("/v1/sessions/{sid}"):
            assert op.get("security") == [{"HTTPBearer": []}], f"{where} is not marked as needing the token"
            assert {"401", "404"} <= set(op["responses"]), f"{where} does not document 401/404"
    assert "Problem" in schema["components"]["schemas"]
    assert "HTTPValidationError" not in schema["components"]["schemas"], "validation errors must be problems"
