"""Tests that need a Debian package this machine may lack (the ARM cross compiler, QEMU,
Chromium): without it they are skipped, saying which packages to install — unless
AUTAREP_REQUIRE_DEBIAN_PACKAGES=1 (`.ci/run` sets it after installing them), which makes that a
failure: CI never passes by skipping."""

import os

import pytest


def require(missing: list[str], what: str) -> None:
    """Skip (or, under AUTAREP_REQUIRE_DEBIAN_PACKAGES=1, fail) the test when ``missing``
    (Debian package names) is not empty; ``what`` names the tests that need them."""
    if not missing:
        return
    message = f"{what} need: apt install {' '.join(missing)}"
    if os.environ.get("AUTAREP_REQUIRE_DEBIAN_PACKAGES") == "1":
        pytest.fail(message)
    pytest.skip(message)
