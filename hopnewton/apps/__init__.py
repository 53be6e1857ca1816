"""The entry points behind scripts/ and the console scripts: argument parsing and ``main``, above training and
evaluation alike."""
