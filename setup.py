"""The one thing pyproject.toml cannot say stably: the ortho engine's optional C extension.

``geoortho.mosaic._ndi`` is SciPy's exact feature transform (the nearest valid pixel of every pixel, SciPy's choice
among equidistant ones) for the mosaic, whose default path then imports no SciPy (without it: SciPy's own, imported
when needed; ``geoortho.mosaic.distance.NATIVE``). ``geoortho.mosaic._cut`` is the seam cut's move (its graph, costs and
Boykov-Kolmogorov minimum cut: the numpy path with PyMaxflow is the reference and the fallback,
``geoortho.mosaic.expansion.NATIVE``). ``geoortho.ortho._native`` is the engine's fused per-pixel loop (plain C, Python's buffer protocol only, no numpy
headers). It is optional: without a C compiler the install goes on and the engine uses its numpy path
(``geoortho.ortho.native.AVAILABLE`` tells which one runs). ``geoortho.ortho._visibility`` is the occlusion march
(the same arithmetic as the numba kernels, which are the fallback: ``geoortho.ortho.visibility_native.AVAILABLE``).
``geoortho.stereo._sgm`` and ``_sgm_costs`` are the dense matcher's aggregation and cost loops (the numba kernels of
``geoortho.stereo.sgm`` are the reference and the fallback: ``geoortho.stereo.sgm_native.AVAILABLE``).
"""

from setuptools import Extension, setup

setup(ext_modules=[Extension("geoortho.mosaic._ndi", ["geoortho/mosaic/_ndi.c"], optional=True,
                             extra_compile_args=["-O3", "-ffp-contract=off"]),
                   Extension("geoortho.mosaic._cut", ["geoortho/mosaic/_cut.c"], optional=True,
                             depends=["geoortho/mosaic/_maxflow.h"], extra_compile_args=["-O3", "-ffp-contract=off"]),
                   Extension("geoortho.ortho._native", ["geoortho/ortho/_native.c"], optional=True,
                             extra_compile_args=["-O3", "-fno-math-errno"]),
                   Extension("geoortho.ortho._visibility", ["geoortho/ortho/_visibility.c"], optional=True,
                             extra_compile_args=["-O3", "-fno-math-errno"]),
                   Extension("geoortho.stereo._sgm", ["geoortho/stereo/_sgm.c"], optional=True,
                             depends=["geoortho/stereo/_sgm_common.h"], extra_compile_args=["-O3", "-fno-math-errno"]),
                   Extension("geoortho.stereo._sgm_costs", ["geoortho/stereo/_sgm_costs.c"], optional=True,
                             depends=["geoortho/stereo/_sgm_common.h"], extra_compile_args=["-O3", "-fno-math-errno"])])
