"""Co-simulation: plants, the fmpy master, engines, run directories, experiments and the CLI."""
