import pytest

from tests.stages.train.upstream import build_upstream


@pytest.fixture(scope="session")
def upstream(tmp_path_factory):
    """decompose + contacts + synthesize artifacts of two cheap objects."""
    return build_upstream(tmp_path_factory.mktemp("train_data"))
