"""Point clouds to meshes: loading, segmenting and reconstructing a cloud, then planning on the mesh."""
