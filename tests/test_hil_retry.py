"""The one retry rule of the HIL tests (bridge_rig.retry_explained): a failure is tried again only
when a stall measured outside the suffering process explains it, at most three times in all."""

from __future__ import annotations

import pytest

from bridge_rig import retry_explained


def _script(*outcomes):
    """An attempt function that plays ``outcomes``: "pass", or (what, why) for a failure."""
    calls = []

    def attempt(k: int):
        calls.append(k)
        o = outcomes[k]
        return (f"result {k}", None) if o == "pass" else (None, o)
    return attempt, calls


def test_a_pass_at_once_is_one_attempt() -> None:
    attempt, calls = _script("pass")
    result, log = retry_explained(attempt)
    assert result == "result 0" and calls == [0] and log == ["attempt 1: passed"]


def test_an_explained_failure_is_tried_again_and_the_log_says_why() -> None:
    attempt, calls = _script(("FOLLOWING_ERROR", "the loop's CPU stalled 90 ms"), "pass")
    result, log = retry_explained(attempt)
    assert result == "result 1" and calls == [0, 1]
    assert log == ["attempt 1: FOLLOWING_ERROR; the loop's CPU stalled 90 ms", "attempt 2: passed"]


def test_a_failure_nothing_explains_fails_at_once() -> None:
    attempt, calls = _script(("POWER_UP", None), "pass")
    with pytest.raises(pytest.fail.Exception, match="POWER_UP, and no measured stall explains it"):
        retry_explained(attempt)
    assert calls == [0]


def test_three_explained_failures_fail() -> None:
    attempt, calls = _script(*[("DRIVER", "the emulator stalled 40 ms")] * 3, "pass")
    with pytest.raises(pytest.fail.Exception, match="3 attempts failed, each explained"):
        retry_explained(attempt)
    assert calls == [0, 1, 2]
