import pytest

from motor_twin.config import load_session


@pytest.fixture
def default_session():
    return load_session(None)
