"""Training of the grasp models: `python -m dexgrasp_system.train` (see train/__main__.py, train/loops.py)."""
