"""Shipped data, installed as the package ``cosim.configs``: scenarios, network profiles, codec models.

Nothing here is code; :mod:`cosim.resources` finds these files by name, in a
source checkout and in an installed package alike.
"""
