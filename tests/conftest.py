import pytest

from motor_twin.config import load_session


@pytest.fixture
def default_session():
    return load_session(None)


@pytest.fixture
def pair_factory():
    from bus_helpers import Pair

    made = []

    def make(*overrides, enable=True, lockstep=True, drive=None, drive_eds=None):
        pair = Pair(*overrides, enable=enable, lockstep=lockstep, drive=drive, drive_eds=drive_eds)
        made.append(pair)
        return pair

    yield make
    for pair in made:
        pair.close()
