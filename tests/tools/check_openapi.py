"""Checks the station's OpenAPI document with the standard validator, and real answers
against it.

    check_openapi.py SPEC.json [EXCHANGES.json]

SPEC.json must validate as OpenAPI 3.1 (openapi-spec-validator). Each exchange in
EXCHANGES.json, {"path": template, "method", "status", "body"}, must be a documented
response of a documented operation, and a JSON body must validate against the documented
schema (JSON Schema 2020-12, as OpenAPI 3.1 uses); a JSON request ("request") that was
accepted must fit its documented request schema, and one refused with 400 must not.
Prints every mismatch; exits 1 if any.
"""

import copy
import json
import sys

from jsonschema import Draft202012Validator
from openapi_spec_validator import validate
from referencing import Registry, Resource
from referencing.jsonschema import DRAFT202012

BASE = "urn:vibrobot:openapi"


def absolute_refs(schema):
    """The schema with every local $ref pointing into the document by its URI."""
    if isinstance(schema, dict):
        out = {}
        for key, value in schema.items():
            if key == "$ref" and isinstance(value, str) and value.startswith("#"):
                out[key] = BASE + value
            else:
                out[key] = absolute_refs(value)
        return out
    if isinstance(schema, list):
        return [absolute_refs(item) for item in schema]
    return schema


def check_request(where, operation, x, registry):
    """A JSON request body and its answer agree with the documented request schema: a
    request accepted (2xx) fits it, and one refused as malformed (400) does not."""
    if x.get("request") is None:
        return 0
    schema = (
        operation.get("requestBody", {}).get("content", {}).get("application/json", {}).get("schema")
    )
    if schema is None:
        return 0
    validator = Draft202012Validator(absolute_refs(schema), registry=registry)
    errors = [e.message for e in validator.iter_errors(x["request"])]
    if 200 <= x["status"] < 300 and errors:
        print(f"{where}: accepted a request its schema refuses: {errors}")
        return 1
    if x["status"] == 400 and not errors:
        print(f"{where}: refused as malformed a request its schema allows: {json.dumps(x['request'])}")
        return 1
    return 0


def main():
    with open(sys.argv[1]) as f:
        spec = json.load(f)
    validate(spec)
    print(f"{sys.argv[1]}: valid OpenAPI {spec['openapi']}, {len(spec['paths'])} paths")
    if len(sys.argv) < 3:
        return 0
    with open(sys.argv[2]) as f:
        exchanges = json.load(f)
    registry = Registry().with_resource(
        BASE, Resource(contents=copy.deepcopy(spec), specification=DRAFT202012)
    )
    failures = 0
    for x in exchanges:
        where = f"{x['method'].upper()} {x['path']} -> {x['status']}"
        operation = spec["paths"].get(x["path"], {}).get(x["method"])
        if operation is None:
            print(f"{where}: operation not documented")
            failures += 1
            continue
        response = operation["responses"].get(str(x["status"]))
        if response is None:
            print(f"{where}: status not documented (documented: {sorted(operation['responses'])})")
            failures += 1
            continue
        failures += check_request(where, operation, x, registry)
        content = response.get("content", {})
        if x.get("body") is None:
            continue
        media = content.get("application/json")
        if media is None or "schema" not in media:
            print(f"{where}: a JSON body where none is documented")
            failures += 1
            continue
        validator = Draft202012Validator(absolute_refs(media["schema"]), registry=registry)
        errors = sorted(validator.iter_errors(x["body"]), key=lambda e: list(e.path))
        for error in errors:
            print(f"{where}: {list(error.path)}: {error.message}")
        failures += len(errors)
    print(f"{len(exchanges)} answers checked, {failures} mismatches")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
