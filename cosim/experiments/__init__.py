"""Experiments that run many scenarios and write a table and a plot under results/."""
