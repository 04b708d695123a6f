"""qjulia: sphere-traced images and watertight printable meshes of quaternion Julia sets.

Quick use::

    import qjulia
    scene = qjulia.Scene.from_toml("examples/classic.toml")
    result = qjulia.render(scene)          # result.image (H, W, 3), result.hits, result.stats
    mesh = qjulia.mesh(scene)              # mesh.vertices, mesh.faces, mesh.stats
"""
from __future__ import annotations

__version__ = "0.1.0"

from .scene import Scene, SceneError  # noqa: E402
from .renderer import render  # noqa: E402

__all__ = ["Scene", "SceneError", "render", "mesh", "__version__"]


def mesh(scene, **kwargs):
    """Mesh the scene's iso-surface; see :func:`qjulia.pipeline.mesh`."""
    from .pipeline import mesh as _mesh
    return _mesh(scene, **kwargs)
