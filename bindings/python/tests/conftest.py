import importlib
import importlib.util
import os
import tempfile
import warnings

import gymnasium as gym
import numpy as np
import pytest

import mpg

ALL_IDS = mpg.ids()


def pytest_configure(config):
    # RewardModel's preset defaults generate demos into the data dir: keep them out of the
    # user's cache, in one directory for the whole run.
    os.environ["MPG_DATA_DIR"] = tempfile.mkdtemp(prefix="mpg-test-data-")


def pytest_report_header(config):
    return f"mpg {mpg.__version__}: {len(ALL_IDS)} env ids"


@pytest.fixture
def no_warnings():
    """Fail the test on any warning gymnasium or numpy raises inside the block."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        yield caught
    msgs = [str(w.message) for w in caught]
    assert not msgs, msgs


def box_action(env, rng):
    """A reproducible in-space action for `env` (a single env's action space)."""
    space = env.action_space
    if isinstance(space, gym.spaces.Discrete):
        return int(rng.integers(space.n))
    return rng.uniform(space.low, space.high).astype(np.float32)


# The optional torch stage (run_tests.sh --torch) sets MPG_TEST_TORCH=1: there a test whose
# package is missing fails instead of skipping, so the stage cannot pass by testing nothing.
TORCH_STAGE = os.environ.get("MPG_TEST_TORCH") == "1"


def need(module):
    """Import `module` for a test of the optional stage: skip without it, fail in that stage."""
    if importlib.util.find_spec(module.split(".")[0]) is None:
        if TORCH_STAGE:
            pytest.fail(f"{module} is missing in the torch stage (bindings/python/requirements-torch.txt)")
        pytest.skip(f"{module} not installed (bindings/python/run_tests.sh --torch installs it)")
    return importlib.import_module(module)
