import pytest

from tests.stages.train.upstream import build_upstream, evaluate_sections, run


@pytest.fixture(scope="session")
def trained(tmp_path_factory):
    """Upstream artifacts plus tiny trained models (every model, the DexMove ablations too)."""
    data = build_upstream(tmp_path_factory.mktemp("eval_data"))
    run("train", data, evaluate_sections())
    return data
