"""Shared pytest configuration: the markers our tests use, and how the suite shares two cores.

The suite runs on two pytest-xdist workers (``-n 2 --dist loadgroup`` in pyproject.toml). Every
test that starts processes, opens sockets or runs on a mock world's clock is put in one group,
``realtime``, so those run one at a time on one worker, as they did before the suite was split,
while the pure computations (simulators, margins, configuration) fill the other core.
"""

import pytest

#: test modules with processes, sockets, or a world on wall-clock time: run one at a time
REALTIME_MODULES = ("test_benchmarks_run", "test_boat_cli", "test_daemon_", "test_demo", "test_faults_",
                    "test_fence_mock", "test_fuzz_mavlink", "test_links_scale", "test_mission_client",
                    "test_mock_", "test_signing_team", "test_sitl_backend")


def pytest_configure(config):
    config.addinivalue_line("markers", "sitl: end-to-end on a real ArduPilot SITL build (ARDUPILOT_DIR or "
                                       "$HOME/ardupilot); runs only when selected with -m sitl")


def pytest_collection_modifyitems(config, items):
    for item in items:
        name = item.module.__name__.rsplit(".", 1)[-1] if item.module is not None else ""
        if name.startswith(REALTIME_MODULES):
            item.add_marker(pytest.mark.xdist_group("realtime"))
