import pytest


@pytest.fixture(scope="session")
def device():
    from harness.kernels import Device
    return Device()
