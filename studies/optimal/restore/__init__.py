"""The throwaway diagnostics of docs/optimal_logs/restore/ (why the last penalty stage stops short of periodic), each
run as ``python -m studies.optimal.restore.<name> HOP_JSON`` (studies/README.md)."""
