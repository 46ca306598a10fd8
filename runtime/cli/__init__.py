"""The ``maryland`` command line: the top floor, above every other layer.

`main` builds the parser from one module per group of subcommands, each
holding its parsers beside their handlers: `model_commands` (generate, ik,
fk, info, demo), `run_commands` (gains, simulate, animate), `study_commands`
(sweep, tune, workspace) and `export_commands` (export-mjcf); `options` holds
the options several share. Errors exit non-zero with one line on stderr,
never a traceback. Heavy modules (SymPy, python-control, Matplotlib) are
imported by the handlers that need them, so ``maryland ik`` starts fast and
only ``maryland generate`` imports SymPy (from ``derive/``).
"""
