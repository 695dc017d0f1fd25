"""Shared fixtures: the default configs, loaded once."""

import pytest

from hil.control.config import load_gains
from hil.sim.plant import load_plant_config
from hil.sim.samples import load_samples


@pytest.fixture(scope="session")
def gains():
    return load_gains()


@pytest.fixture(scope="session")
def plant_cfg():
    return load_plant_config()


@pytest.fixture(scope="session")
def samples():
    return load_samples()
