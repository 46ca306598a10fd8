"""What a run is made of: its trajectory (`.trajectory`) and its settings (`.settings`).

The ground floor of `..`: imports nothing else of it.
"""
