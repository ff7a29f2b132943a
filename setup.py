"""The package's one compiled module; everything else about the package is in pyproject.toml.

``autarep_hw.joint_loops``: the per-joint loops of a control period (autarep_hw/joint_loops.pyi),
compiled on install with the machine's C compiler and Python's headers. Warnings are errors, and
no fused multiply-add: each result is the double the Python loops it replaced gave, so every
figure the docs quote regenerates to the same digits.
"""

from setuptools import Extension, setup

setup(ext_modules=[Extension(
    "autarep_hw.joint_loops", sources=["autarep_hw/joint_loops.c"],
    extra_compile_args=["-std=c11", "-O2", "-ffp-contract=off", "-Wall", "-Wextra", "-Werror"])])
