"""The results section in one command: the plan (what is evaluated), the run, the report and its tables."""
