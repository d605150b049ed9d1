"""Builds the compiled parts (metadata is in pyproject): the plant's ROS3P stepper, one
scenario (plant_emulator/_lugre.c) and N at once (_lugre_batch.c, same core ros3p.h), and
the float laws over N scenarios (controller/law/_batched.c)."""

from setuptools import Extension, setup

FLAGS = ["-O2", "-std=c99", "-Wall", "-Wextra"]
# the batched kernels: -O3 lets the compiler overlap the lanes; contraction stays off (no
# FMA) and no value-changing option is set, so every operation rounds as the scalar
# code's does
BATCH_FLAGS = ["-O3", "-std=c99", "-ffp-contract=off", "-Wall", "-Wextra"]

setup(
    ext_modules=[
        Extension("plant_emulator._lugre", ["plant_emulator/_lugre.c"],
                  depends=["plant_emulator/ros3p.h"], extra_compile_args=FLAGS),
        Extension("plant_emulator._lugre_batch", ["plant_emulator/_lugre_batch.c"],
                  depends=["plant_emulator/ros3p.h"], extra_compile_args=BATCH_FLAGS),
        Extension("controller.law._batched", ["controller/law/_batched.c"],
                  extra_compile_args=BATCH_FLAGS),
    ],
)
