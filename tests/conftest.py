"""Shared pytest configuration: the markers our tests use."""


def pytest_configure(config):
    config.addinivalue_line("markers", "sitl: end-to-end on a real ArduPilot SITL build (ARDUPILOT_DIR or "
                                       "$HOME/ardupilot); runs only when selected with -m sitl")
