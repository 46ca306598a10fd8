"""What a person reads: results files, plots, the HTML report and animations.

Owns `run_folder` (a run's CSV, NPZ, metrics.json, params.toml and plots,
each written atomically), `plots` (Matplotlib, Agg backend, selected here
once), `workspace_plots`, `report` (one self-contained HTML page) and
`animation` (GIF/MP4).

May import `..studies`, `..sim`, `..model`, `..errors` and `..fileio`.
"""
