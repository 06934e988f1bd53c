"""Scenario loading, the simulated station, and (later) the hardware station and trial supervisor."""
