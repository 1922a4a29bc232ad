"""Builds the C physics kernel (pipeline/sim/kernel.c) with cffi; all else is in pyproject."""

from setuptools import setup

setup(cffi_modules=["pipeline/sim/_kernel_build.py:ffibuilder"])
