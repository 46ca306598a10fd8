"""Shipped parameter files (TOML), loaded by `..params.Params.preset`."""
