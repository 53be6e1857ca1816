"""Plumbing with no physics: the one-line CLI errors, output paths, size limits, numeric field checks, config trees
(``key=value`` overrides, the config.json round trip), host info (the commit, the device's name)."""
