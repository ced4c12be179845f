"""Plans shared by several test modules, computed once per session (a module of its own: a
`from conftest import` would find test/ros_real/conftest.py once that one is loaded)."""
import functools


@functools.lru_cache(maxsize=None)
def planned(shape: str, faces: int = 4000, grasps: bool = False, params: tuple = (), **kw):
    """Plan once per (shape, size, parameter overrides as ((name, value), ...)) for the session."""
    from rope_caging.pipeline import plan_mesh
    from rope_caging.objects.shapes import SHAPES

    mesh = SHAPES[shape](faces_hint=faces, **kw)
    return mesh, plan_mesh(mesh.vertices, mesh.faces, dict(params), grasps=grasps)


KEEP_ALL = (("cage.keep_all", True),)  # every certified ring, cage or not (tests of the stretch)
