import pytest

from pipeline import registry


@pytest.fixture
def toy(monkeypatch, tmp_path):
    """Registers the toy stages (also in spawned workers) and returns a params file path."""
    monkeypatch.setenv(registry.STAGES_PACKAGE_ENV, "tests.pipeline.toy_stages")
    import tests.pipeline.toy_stages  # noqa: F401

    params = tmp_path / "params.yaml"
    params.write_text(
        "toy_numbers:\n  n_items: 10\ntoy_total: {}\n"
        "profiles:\n  full:\n    toy_numbers: {n_items: 50}\n"
    )
    return params
