"""Rendering: shading and value maps, image output, and the render pipeline.

* :mod:`.shade`    Blinn-Phong, ambient occlusion, background, value maps, display transform
* :mod:`.image`    PNG (8/16-bit) and raw-buffer output
* :mod:`.pipeline` Scene -> rays -> trace -> shade -> RenderResult
"""
