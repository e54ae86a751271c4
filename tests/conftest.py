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
