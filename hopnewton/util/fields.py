"""The one check that every config dataclass's numeric fields share: finite, and non-negative or positive."""

from __future__ import annotations

import math
import numbers
from dataclasses import fields


def check_numbers(cfg, positive: tuple[str, ...] = (), prefix: str | None = None) -> None:
    """Raise ValueError naming the first numeric field of the dataclass ``cfg`` that is not a finite number >= 0
    (> 0 for the fields named in ``positive``): "``prefix``.name must be a non-negative finite number, got -1.0".

    ``prefix`` defaults to the class's name; booleans and non-numeric fields are skipped.
    """
    prefix = prefix or type(cfg).__name__
    for f in fields(cfg):
        value = getattr(cfg, f.name)
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            continue
        strict = f.name in positive
        if not (math.isfinite(value) and (value > 0.0 if strict else value >= 0.0)):
            kind = "positive" if strict else "non-negative"
            raise ValueError(f"{prefix}.{f.name} must be a {kind} finite number, got {value!r}")
