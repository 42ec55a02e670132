import numpy as np
import pytest

import pliant


@pytest.fixture(scope="session")
def bar_mesh():
    return pliant.default_bar()


@pytest.fixture()
def held_bar(bar_mesh):
    """The default bar held over its last 2 cm at each end, as in ``pliant demo``."""
    body = pliant.ElasticBody(bar_mesh)
    ends = body.nodes_where(lambda X: np.abs(X[:, 0]) >= 0.14 - 1e-9)
    body.anchor(ends)
    return body
