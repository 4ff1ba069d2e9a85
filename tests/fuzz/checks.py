"""Response checks for tests/fuzz.rs, loaded by schemathesis through
SCHEMATHESIS_HOOKS.

`no_server_fault` replaces schemathesis's `not_a_server_error`: every 5xx
is a failure except the two the API documents as the operator's bounds,
which a valid request can meet on a busy or slow server:
503 `/problems/busy` (the plan queue is full) and 504
`/problems/plan-timeout` (the plan ran past the time limit). Either must
still be a problem document of that type, so a 500 or a bare 504 fails.
"""

import schemathesis

OPERATOR_BOUNDS = {503: "/problems/busy", 504: "/problems/plan-timeout"}


@schemathesis.check
def no_server_fault(ctx, response, case):
    status = response.status_code
    if status < 500:
        return None
    expected = OPERATOR_BOUNDS.get(status)
    if expected is not None:
        try:
            kind = response.json().get("type")
        except Exception:
            kind = None
        if kind == expected:
            return None
    raise AssertionError(f"server error {status}: {response.text[:400]}")
