"""Session-wide settings shared by the test modules."""

import os

import pytest
from pymavlink import mavutil

from bench.hil.build import BUILD_DIR_ENV


@pytest.fixture(scope="session", autouse=True)
def hil_build_dir(tmp_path_factory):
    """One build directory for the firmware ELF and the simulator, for the whole session
    (subprocesses such as ``bench emulate --firmware`` and the perf scripts inherit it)."""
    path = tmp_path_factory.mktemp("bench-hil")
    before = os.environ.get(BUILD_DIR_ENV)
    os.environ[BUILD_DIR_ENV] = str(path)
    yield path
    if before is None:
        os.environ.pop(BUILD_DIR_ENV, None)
    else:
        os.environ[BUILD_DIR_ENV] = before


@pytest.fixture
def peer():
    """A vehicle-side pymavlink endpoint listening on a free loopback port."""
    conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=1, source_component=1)
    yield conn
    conn.close()
