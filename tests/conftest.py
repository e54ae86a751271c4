import socket

import pytest

from cellpuncture.plant.catalogue import get_plant


@pytest.fixture(scope="session")
def light():
    return get_plant("book-ch3-lightly-damped")


@pytest.fixture(scope="session")
def printed():
    return get_plant("book-ch3")


def pytest_addoption(parser):
    parser.addoption("--daq-device", default=None, help="run the real NI-DAQmx device test on this device")


@pytest.fixture
def free_port():
    """A function returning a UDP port on 127.0.0.1 that was free a moment ago."""
    def pick() -> int:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        s.close()
        return port
    return pick
