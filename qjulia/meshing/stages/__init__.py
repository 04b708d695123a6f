"""The stages of one mesh job, a module each, in the order the driver
(:func:`qjulia.meshing.pipeline.mesh`) calls them: job (the plan), then the surface
stages sample, extract (marching cubes), weld, clean, thicken, simplify (run in that order
by brick, :func:`qjulia.meshing.stages.brick.one_brick`), then base (the flat base cut),
scale, hollow, gate, report (with colors, the vertex colours), result (the MeshResult);
export (MeshResult.save, the file and its sidecar) writes. Their typed inputs and outputs
are in types. Of the surface stages, sample, extract and weld are thin wrappers (phase,
progress, lap) over functions with explicit inputs (sample_field, march_field, weld_field);
clean calls on_cap and to_scene, then does its own work (repair.clean choosing the components,
the winding, the dust warning, the Solid); simplify (simplify_solid) resolves the goal and
falls back with a warning around simplify_mesh; thicken has no such function (it calls
qjulia.meshing.thickening.thicken_thin with the job's inputs). A bricked job's brick tasks
(qjulia.distributed.bricks) call sample_field, march_field and weld_field with a brick's
inputs, and where a brick's step differs their own functions of the same stage modules:
clean's pieces (the components are chosen at the stitch) and simplify's simplify_locked (the
seam vertices locked; bricks do not use simplify_mesh); the bricked thickening (thin_task,
thick_task) calls march_field and weld_field, not thicken.
A stage calls down (into the library modules, types, job and export), never back into the
driver; among the stages only brick (the surface stages) and report (colors)
call other stages.
"""
