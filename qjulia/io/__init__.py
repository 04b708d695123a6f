"""File output below every stage: the one atomic writing funnel and output-path checks.

Nothing in qjulia creates an output file except through :mod:`qjulia.io.files`.
"""
