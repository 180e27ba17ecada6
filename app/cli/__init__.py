"""The snakevhc command line: one module per command family (main, run, nodes, serve)."""
