"""Writing results: tables, reports, Rerun recordings (the outputs step of the pipeline)."""
