"""What leaves the program, below every stage: the one file-writing funnel (output sets
committed as transactions, with their lock and the records that tie a sidecar to its file),
the checks on files given as input, and the phase-by-phase progress reports.

Nothing in qjulia creates an output file except through :mod:`qjulia.io.files`.
"""
