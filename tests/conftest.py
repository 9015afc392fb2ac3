import os

import numpy as np
import pytest

os.environ.setdefault("OMP_NUM_THREADS", "1")


@pytest.fixture(scope="session", autouse=True)
def _warp_quiet():
    import warp as wp

    wp.config.log_level = wp.LOG_WARNING
    wp.init()
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover
        pass


@pytest.fixture(scope="session")
def vehicle():
    from corl_warp.assets import REFERENCE_VEHICLE
    from corl_warp.vehicle import load_vehicle

    return load_vehicle(REFERENCE_VEHICLE)


@pytest.fixture
def rng():
    return np.random.default_rng(1234)
