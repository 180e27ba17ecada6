"""Built-in scenarios (TOML)."""
