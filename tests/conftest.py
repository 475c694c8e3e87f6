"""Session set-up shared by every test module."""

import os

import pytest

from perchbench.analysis.gain_cache import CACHE_ENV


@pytest.fixture(autouse=True, scope="session")
def _private_gain_cache(tmp_path_factory):
    """Designed gains are cached in a folder of this session (and of each xdist worker), never in the
    user's cache: a test run neither reads entries it did not write nor leaves any behind."""
    previous = os.environ.get(CACHE_ENV)
    os.environ[CACHE_ENV] = str(tmp_path_factory.mktemp("gain-cache"))
    yield
    if previous is None:
        os.environ.pop(CACHE_ENV, None)
    else:
        os.environ[CACHE_ENV] = previous
