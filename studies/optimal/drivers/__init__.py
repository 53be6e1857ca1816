"""The drivers of docs/optimal_logs/closed_loop/: one script per log, each run as
``python -m studies.optimal.drivers.<name> ARGS`` (studies/README.md)."""
