"""Builds the compiled parts (metadata is in pyproject): the plant's ROS3P stepper, one
scenario (plant_emulator/plant/_lugre.c) and N at once (_lugre_batch.c, same core ros3p.h), and
the float laws over N scenarios (controller/law/_batched.c)."""

from setuptools import Extension, find_packages, setup

FLAGS = ["-O2", "-std=c99", "-Wall", "-Wextra"]
# the batched kernels: -O3 lets the compiler overlap the lanes; contraction stays off (no
# FMA) and no value-changing option is set, so every operation rounds as the scalar
# code's does
BATCH_FLAGS = ["-O3", "-std=c99", "-ffp-contract=off", "-Wall", "-Wextra"]

setup(
    # every package under controller/ and plant_emulator/, and the wire files of dbc/ as
    # controller.dbc (pyproject maps the folder)
    packages=[*find_packages(include=["controller", "controller.*", "plant_emulator",
                                      "plant_emulator.*"]), "controller.dbc"],
    ext_modules=[
        Extension("plant_emulator.plant._lugre", ["plant_emulator/plant/_lugre.c"],
                  depends=["plant_emulator/plant/ros3p.h"], extra_compile_args=FLAGS),
        Extension("plant_emulator.plant._lugre_batch", ["plant_emulator/plant/_lugre_batch.c"],
                  depends=["plant_emulator/plant/ros3p.h"], extra_compile_args=BATCH_FLAGS),
        Extension("controller.law._batched", ["controller/law/_batched.c"],
                  extra_compile_args=BATCH_FLAGS),
    ],
)
