"""The mesh kernel: the Surface, mesh preparation, the height field, critical points, the initial rings and the stretching of rings on the surface."""
