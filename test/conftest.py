import functools
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))


@functools.lru_cache(maxsize=None)
def planned(shape: str, faces: int = 4000, grasps: bool = False, **kw):
    """Plan once per (shape, size) for the whole test session."""
    from rope_caging.pipeline import plan_mesh
    from rope_caging.shapes import SHAPES

    mesh = SHAPES[shape](faces_hint=faces, **kw)
    return mesh, plan_mesh(mesh.vertices, mesh.faces, grasps=grasps)


@pytest.fixture
def plan_of():
    return planned
