import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))


@pytest.fixture(scope="session")
def stage_model():
    from frictionstage.bondgraph import derive

    return derive("stage")


@pytest.fixture(scope="session")
def stage_compiled(stage_model):
    from frictionstage.bondgraph import compile_model

    return compile_model(stage_model)
