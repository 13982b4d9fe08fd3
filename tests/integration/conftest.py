"""Fixtures of the end-to-end tests."""

import pytest
from service_helpers import Server, stop_process


@pytest.fixture
def cleanup():
    """A list the test appends its servers and processes to; each is stopped when the test ends."""
    procs: list = []
    yield procs
    for p in procs:
        if isinstance(p, Server):
            p.stop()
        else:
            stop_process(p)
