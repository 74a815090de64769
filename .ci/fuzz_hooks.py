"""Checks the API fuzzer adds to schemathesis's own (loaded through SCHEMATHESIS_HOOKS)."""
import schemathesis

# docs/service.md, "Limits": a 422 is at most 100 field errors and 32 KiB of them.
MAX_ERROR_REPLY = 64 * 1024


@schemathesis.check
def bounded_error_reply(ctx, response, case):
    """No refusal is larger than 64 KiB, whatever the request."""
    if response.status_code >= 400 and len(response.content) > MAX_ERROR_REPLY:
        raise AssertionError(
            f"a {response.status_code} reply of {len(response.content)} bytes "
            f"(the limit is {MAX_ERROR_REPLY})")
