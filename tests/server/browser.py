"""The system Chromium that the dashboard's browser tests drive through Playwright."""

from __future__ import annotations

import os
import shutil

import pytest


def chromium() -> str:
    """Debian's chromium executable. Where it is absent the calling test module is skipped, except in CI
    (CI=true), where it must run: .ci/run installs it. Call it at module level."""
    path = shutil.which("chromium") or shutil.which("chromium-browser")
    if path is None and os.environ.get("CI", "").lower() != "true":
        pytest.skip("chromium is not installed (apt-get install chromium)", allow_module_level=True)
    if path is None:
        pytest.fail("CI=true but chromium is not installed: .ci/run installs it", pytrace=False)
    return path
