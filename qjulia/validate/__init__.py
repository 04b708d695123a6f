"""Mesh-vs-march validation: does the exported mesh describe the ray-marched surface?

* :mod:`.raster`  pyrender offscreen depth and silhouettes of a mesh (EGL)
* :mod:`.metrics` IoU, boundary and depth error of a view, vertex level error, diff image
* :mod:`.report`  the validation run over the scene camera and orbit views
"""
