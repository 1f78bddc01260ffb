"""Readers for other tools' files (NavSim metric caches and submissions) that need neither nuplan nor navsim."""
