"""Scenario files and assets shipped with snakevhc."""
