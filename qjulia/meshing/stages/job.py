"""The plan stage of a mesh job: :class:`MeshJob`, what every stage reads (the scene, grid,
iso-level, iterations, packed parameters, goal, warnings, reporter and phase clock), made by
:func:`start` from the grid plan (:mod:`qjulia.meshing.plan`).
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ...io.progress import Reporter, phase_clock, reporter
from ...scene import Scene
from ..plan import mesh_grid, mesh_setup
from ..sampling import Grid
from .types import Goal

@dataclass
class MeshJob:
    """What every stage of one mesh job reads: the scene, the grid, the iso-level (scene
    units), iterations, the auto-detail record (or None), the packed parameters P (float64),
    whether c is dust, the goal, the warnings so far (appended to), the reporter and the phase
    clock (phase: seconds by stage; lap(name) closes a stage, see qjulia.io.progress.phase_clock)."""
    scene: Scene
    grid: Grid
    level: float
    iterations: int
    auto: dict | None
    P: np.ndarray
    dust: bool
    goal: Goal
    warnings: list
    rep: Reporter
    phase: dict
    lap: Callable
    tic: float

    @property
    def n(self) -> int:
        return self.grid.n


def start(scene: Scene, *, resolution: int | None = None, goal: Goal = Goal(), iterations: int | None = None,
          progress: Reporter | None = None) -> MeshJob:
    """The job: grid (:func:`mesh_grid`), level, warnings and parameters (:func:`mesh_setup`,
    which raises repair.MeshError first when the voxel is too coarse)."""
    rep = reporter(progress)
    tic = time.perf_counter()
    phase, lap = phase_clock(tic)
    grid = mesh_grid(scene, int(resolution or scene.mesh.resolution))
    level, warnings, it, auto, P, dust = mesh_setup(scene, grid, iterations=iterations, rep=rep)
    lap("detail")
    return MeshJob(scene, grid, level, it, auto, P, dust, goal, warnings, rep, phase, lap, tic)
