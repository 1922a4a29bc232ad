"""Builds the C kernels with cffi: the physics loop (pipeline/sim/kernel.c) and the vision
tests (pipeline/vision/kernel.c); all else is in pyproject."""

from setuptools import setup

setup(
    cffi_modules=[
        "pipeline/sim/_kernel_build.py:ffibuilder",
        "pipeline/vision/_kernel_build.py:ffibuilder",
    ]
)
