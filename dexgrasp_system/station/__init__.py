"""Scenario loading, the simulated station, the hardware station over LCM (and its emulator), the trial."""
