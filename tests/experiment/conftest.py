"""A coverage-table cache shared by the tests that do not test the cache itself."""
import pytest


@pytest.fixture(scope="session")
def shared_cache(tmp_path_factory):
    return tmp_path_factory.mktemp("experiment-coverage-cache")
