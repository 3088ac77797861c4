"""Waiting on a live server: poll until a condition holds, with a wall-clock limit."""

import time
from collections.abc import Callable
from typing import Any


def wait_for(
    fn: Callable[[], Any], timeout: float = 30.0, every: float = 0.05, what: str = ""
) -> Any:
    """Poll `fn` until it returns something truthy (returned); fail after `timeout` s."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = fn()
        if value:
            return value
        time.sleep(every)
    raise AssertionError(f"{what or 'condition'} not met within {timeout} s")
