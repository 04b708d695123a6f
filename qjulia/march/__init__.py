"""What rendering and meshing both drive: cameras, the sphere tracer, automatic detail,
and the colour palettes that images and vertex colours share.

* :mod:`.camera`  pinhole camera (rays for the tracer, intrinsics and pose for pyrender), orbit views
* :mod:`.tracer`  the sphere tracer wrapper (Hits), shadow rays, normals, point values
* :mod:`.detail`  automatic iteration count by a cheap probe
* :mod:`.palette` colour palettes (render albedo, mesh vertex colours)
"""
