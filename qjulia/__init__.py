"""qjulia: sphere-traced images and watertight printable meshes of quaternion Julia sets.

Quick use::

    import qjulia
    scene = qjulia.Scene.from_toml("examples/classic.toml")
    result = qjulia.render(scene)          # result.image (H, W, 3), result.hits, result.stats
    result.save("classic.png")             # atomic PNG (+ json=..., buffers=... like the CLI)
    solid = qjulia.mesh(scene)             # solid.vertices (mm), solid.faces, solid.stats
    solid.save("classic.3mf")              # the mesh and its sidecar classic.3mf.json

The package is layered by pipeline stage (see each subpackage's docstring):
``scene`` and ``io`` at the bottom, then ``fractal`` (the DE numerics), ``march``
(cameras, tracer, auto detail), ``rendering`` and ``meshing`` (siblings), ``validate``,
and ``cli`` on top. The stages are imported on first use, so ``import qjulia``
stays cheap.
"""
from __future__ import annotations

from ._version import __version__
from .scene import Scene, SceneError

__all__ = ["Scene", "SceneError", "render", "mesh", "__version__"]


def render(scene, **kwargs):
    """Render the scene; see :func:`qjulia.rendering.pipeline.render`."""
    from .rendering.pipeline import render as _render
    return _render(scene, **kwargs)


def mesh(scene, **kwargs):
    """Mesh the scene's iso-surface; see :func:`qjulia.meshing.pipeline.mesh`."""
    from .meshing.pipeline import mesh as _mesh
    return _mesh(scene, **kwargs)
