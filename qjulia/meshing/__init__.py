"""Meshing: the iso-surface DE = level as a watertight, printable triangle mesh.

* :mod:`.sampling`  sparse (tracer-seeded flood fill) and dense sampling of the signed field
* :mod:`.extract`   marching cubes per block on global indices, exact welding by grid edge
* :mod:`.repair`    cleaning, components, the validity predicate, simplification, manifold gate
* :mod:`.printprep` print preparation: wall thickness, thickening where thin, flat base, bed contact, hollowing
* :mod:`.export`    encoders by extension (STL, GLB, 3MF, PLY, OBJ) and the mesh writer
* :mod:`.pipeline`  Scene -> MeshResult (millimetres, bed at z = 0)
"""
