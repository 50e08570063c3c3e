"""Simulation: scenarios, simulated humans, robot policies by name, the episode world, config."""
