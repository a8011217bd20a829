"""Built-in example scenarios (TOML files shipped with the package)."""
