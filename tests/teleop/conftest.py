import pytest

from batak.teleop.rig import load_rig


@pytest.fixture(scope="session")
def rig():
    return load_rig()
