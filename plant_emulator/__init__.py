"""Unit mass with LuGre-type dynamic friction (Misovec 1997, chapter 2), as a library."""

from plant_emulator.params import PlantParams, variant
from plant_emulator.stepper import Plant, PlantState

__all__ = ["Plant", "PlantParams", "PlantState", "variant"]
