"""Suite-wide collection rules.

Tests marked `shared` run over the field's own VXA files in ../shared/vxa beside the checkout: an extra
conformance run where that folder exists. Everything the suite needs ships in tests/fixtures, so on a
clone without the folder those tests are deselected, not skipped, and the summary says so once.
"""

from __future__ import annotations

from pathlib import Path

import pytest

pytest_plugins = ("tests.postgres",)  # postgres_cluster, backend, new_db: the tests run on both stores

SHARED_VXA = Path(__file__).resolve().parents[1].parent / "shared" / "vxa"


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if SHARED_VXA.is_dir():
        return
    extra = [item for item in items if item.get_closest_marker("shared")]
    if extra:
        config.hook.pytest_deselected(items=extra)
        items[:] = [item for item in items if not item.get_closest_marker("shared")]


def pytest_terminal_summary(terminalreporter, exitstatus, config: pytest.Config) -> None:
    if not SHARED_VXA.is_dir():
        terminalreporter.write_line(
            f"tests marked 'shared' deselected: {SHARED_VXA} is not beside this checkout (they are an extra "
            "over the field's own VXA files; the project's fixtures in tests/fixtures carry the suite)"
        )
