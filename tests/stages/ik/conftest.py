"""Fixtures for the IK tests: the small hand model and its IK problem."""

import pytest

from tests.stages.ik.hand_model import make_model, make_problem


@pytest.fixture(scope="module")
def model():
    return make_model()


@pytest.fixture(scope="module")
def problem(model):
    return make_problem(model)
