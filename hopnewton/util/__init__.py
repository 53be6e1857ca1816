"""Plumbing with no physics: the command lines (a dataclass each, read by tyro) and their one-line errors, output
paths, size limits, numeric field checks, config trees (``key=value`` overrides, the config.json round trip), host
info (the commit, the device's name)."""
