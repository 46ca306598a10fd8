"""Shipped parameter files (TOML), loaded by `maryland.runtime.params.Params.preset`."""
