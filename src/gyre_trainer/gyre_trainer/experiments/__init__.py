"""Experiments: the agent grid (grid), its statistics (stats), report and figures (report,
plots) and rerun exports (rerun_export)."""
