"""Exploratory studies beside the package, not installed (pyproject.toml's packages.find takes hopnewton and tasks
only): they may import anything from hopnewton, and nothing in hopnewton imports them. Run them from the clone's root
as ``python -m studies.<...>`` (studies/README.md)."""
