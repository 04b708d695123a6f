"""The stages of one mesh job, a module each, in the order the driver
(:func:`qjulia.meshing.pipeline.mesh`) calls them: job (the plan), sample, extract (and
weld), clean, thicken, simplify, finish (flat base, scale, hollow), gate, report (and the
MeshResult), export (MeshResult.save writes). Their typed inputs and outputs are in types.
A stage calls only down (into the library modules and types), never back into the driver
or into another stage.
"""
