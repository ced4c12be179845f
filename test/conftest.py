import functools
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))


@functools.lru_cache(maxsize=None)
def planned(shape: str, faces: int = 4000, grasps: bool = False, params: tuple = (), **kw):
    """Plan once per (shape, size, parameter overrides as ((name, value), ...)) for the session."""
    from rope_caging.pipeline import plan_mesh
    from rope_caging.shapes import SHAPES

    mesh = SHAPES[shape](faces_hint=faces, **kw)
    return mesh, plan_mesh(mesh.vertices, mesh.faces, dict(params), grasps=grasps)


KEEP_ALL = (("cage.keep_all", True),)  # every certified ring, cage or not (tests of the stretch)


@pytest.fixture
def plan_of():
    return planned
