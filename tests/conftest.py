"""Shared fixtures: the default parameters and the folded symbolic registry (built once)."""

from __future__ import annotations

import pytest

from quadgen.model import build, load_params
from quadgen.model.params import Params


@pytest.fixture(scope="session")
def params() -> Params:
    return load_params()


@pytest.fixture(scope="session")
def model(params: Params) -> dict:
    return build(params)
