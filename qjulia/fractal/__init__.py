"""The fractal's numerics: the distance estimator and everything that evaluates it.

* :mod:`.params`       packed parameter arrays (P, T) shared by kernels and twins (no numba)
* :mod:`.kernels`      numba kernels: one point, one ray, and their parallel drivers
* :mod:`.grid_kernels` numba kernels of the mesher: the signed field on grid indices
* :mod:`.reference`    the numpy twins of the kernels (slow, obvious, no numba)
* :mod:`.classify`     escape radius and the dust (disconnectedness) test
"""
