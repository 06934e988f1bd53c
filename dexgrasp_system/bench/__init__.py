"""Benchmarks: ``python -m dexgrasp_system.bench <suite>``; each writes JSON and markdown."""
