"""Sweeps over scenario keys (``dmpc sweep``): specs, runs, plots, codec picks (docs/sweeps.md)."""
