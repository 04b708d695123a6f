"""The stages of one mesh job, a module each, in the order the driver
(:func:`qjulia.meshing.pipeline.mesh`) calls them: job (the plan), then the surface
stages sample, extract (marching cubes), weld, clean, thicken, simplify (run in that order
by brick, :func:`qjulia.meshing.stages.brick.one_brick`), then base (the flat base cut),
scale, hollow, gate, report (with colors, the vertex colours), result (the MeshResult);
export (MeshResult.save, the file and its sidecar) writes. Their typed inputs and outputs
are in types. Each surface stage is a thin wrapper (phase, progress, lap, warnings) over a
function with explicit inputs (sample_field, march_field, weld_field, to_scene, simplify_mesh),
and a bricked job's brick tasks (qjulia.distributed.bricks) call those functions with a
brick's inputs (clean's pieces and simplify's simplify_locked where a brick's step differs:
its components are chosen at the stitch, its seam vertices are locked). A stage calls down (into the library modules, types, job and export), never
back into the driver; among the stages only brick (the surface stages) and report (colors)
call other stages.
"""
