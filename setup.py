"""Builds the compiled parts (metadata is in pyproject): the plant's ROS3P stepper, one
scenario (plant_emulator/plant/_lugre.c) and N at once (_lugre_batch.c), both the one text
ros3p.h at a lane width of 1 and 8, and the float laws over N scenarios
(controller/law/_batched.c); csrc/ holds the helpers they share."""

from setuptools import Extension, find_packages, setup

# one set for every module: -O3 lets the compiler overlap the lanes; contraction stays off
# (no FMA) and no value-changing option is set, so every operation rounds as written and
# as the Python it mirrors (the batched = one-by-one tests hold bit for bit)
FLAGS = ["-O3", "-std=c99", "-ffp-contract=off", "-Wall", "-Wextra"]

PLANT = "plant_emulator/plant/"
ROS3P = [PLANT + "ros3p.h", PLANT + "ros3p_layout.h", "csrc/pyext.h"]

setup(
    # every package under controller/ and plant_emulator/, and the wire files of dbc/ as
    # controller.dbc (pyproject maps the folder)
    packages=[*find_packages(include=["controller", "controller.*", "plant_emulator",
                                      "plant_emulator.*"]), "controller.dbc"],
    ext_modules=[
        Extension("plant_emulator.plant._lugre", [PLANT + "_lugre.c"], include_dirs=["csrc"],
                  depends=ROS3P, extra_compile_args=FLAGS),
        Extension("plant_emulator.plant._lugre_batch", [PLANT + "_lugre_batch.c"],
                  include_dirs=["csrc"], depends=ROS3P, extra_compile_args=FLAGS),
        Extension("controller.law._batched", ["controller/law/_batched.c"],
                  include_dirs=["csrc"], depends=["csrc/pyext.h"], extra_compile_args=FLAGS),
    ],
)
