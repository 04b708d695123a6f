"""The fractal's numerics: the distance estimator and everything that evaluates it.

* :mod:`.params`       packed parameter arrays (P, T) shared by kernels and twins (no numba)
* :mod:`.packets`      numba packet kernels (W rays or points per task, SIMD): what runs
* :mod:`.kernels`      scalar numba kernels (one point, one ray): the readable reference
* :mod:`.grid_kernels` scalar numba kernels of the mesher: the signed field on grid indices
* :mod:`.simd`         the vector width the ``qjulia`` command asks numba for (no numba import)
* :mod:`.reference`    the numpy twins of the kernels (slow, obvious, no numba)
* :mod:`.classify`     escape radius and the dust (disconnectedness) test
"""
