"""Unit mass with LuGre-type dynamic friction (Misovec 1997, chapter 2), as a library."""

from plant_emulator.plant.params import PlantParams, variant
from plant_emulator.plant.stepper import Plant, PlantState

__all__ = ["Plant", "PlantParams", "PlantState", "variant"]
