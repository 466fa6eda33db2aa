"""Monte Carlo sweeps: the engine (trials, workers, journal), the report (summary, plots), the commands, the specs."""
