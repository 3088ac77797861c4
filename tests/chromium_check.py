"""The browser tests' precondition: Debian's Chromium (`app.testing.CHROMIUM`)."""

import os

import pytest

from app.testing import CHROMIUM


def require_chromium() -> None:
    """Skip the test without the browser, or fail it in CI, which installs it (`make test`):
    a missing browser is a failure there."""
    if not os.path.exists(CHROMIUM):
        if os.environ.get("CI"):
            pytest.fail(f"{CHROMIUM} missing: `make test` installs Debian's chromium")
        pytest.skip("Debian chromium not installed (make chromium)")
