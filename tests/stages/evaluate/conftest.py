import pytest

from tests.stages.train.upstream import build_upstream, run, sections


@pytest.fixture(scope="session")
def trained(tmp_path_factory):
    """Upstream artifacts plus tiny trained models."""
    data = build_upstream(tmp_path_factory.mktemp("eval_data"))
    run("train", data, sections())
    return data
