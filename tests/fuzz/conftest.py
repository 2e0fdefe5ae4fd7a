"""The fuzz suite: every test here is marked ``fuzz`` and shares one sandbox process."""

from __future__ import annotations

import tempfile
from pathlib import Path

import pytest

from fuzz.fuzzing import LONG, Sandbox

HERE = Path(__file__).parent


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if HERE in Path(str(item.fspath)).parents:
            item.add_marker(pytest.mark.fuzz)
            if LONG:  # hundreds of examples, each bounded by the sandbox's own time limit
                item.add_marker(pytest.mark.timeout(4 * 3600))


@pytest.fixture(scope="session")
def sandbox(tmp_path_factory):
    """The sandbox, and this process's temporary files (the tests' ``TemporaryDirectory``) in
    the session's temporary folder too, so that the suite writes nowhere else."""
    scratch = tmp_path_factory.mktemp("fuzz")
    (scratch / "tmp").mkdir()
    old, tempfile.tempdir = tempfile.tempdir, str(scratch / "tmp")
    box = Sandbox(str(scratch))
    yield box
    box.close()
    tempfile.tempdir = old
