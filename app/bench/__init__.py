"""Benchmarks: `snakevhc bench core|paths|zenoh|dashboard`, one module each."""
