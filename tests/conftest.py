import pytest


@pytest.fixture(scope="session")
def device():
    from harness.core.device import Device
    return Device()
