"""rope_caging: caging grasps from ropes stretched on a 3D object's surface (Kwok et al., ICRA 2016)."""

__version__ = "0.1.0"
