"""The one thing pyproject.toml cannot say stably: the ortho engine's optional C extension.

``geoortho.ortho._native`` is the engine's fused per-pixel loop (plain C, Python's buffer protocol only, no numpy
headers). It is optional: without a C compiler the install goes on and the engine uses its numpy path
(``geoortho.ortho.native.AVAILABLE`` tells which one runs).
"""

from setuptools import Extension, setup

setup(ext_modules=[Extension("geoortho.ortho._native", ["geoortho/ortho/_native.c"], optional=True,
                             extra_compile_args=["-O3", "-fno-math-errno"])])
