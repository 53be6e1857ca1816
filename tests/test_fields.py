"""hopnewton.util.fields.check_numbers: the one numeric-field check of the config dataclasses."""

from dataclasses import dataclass

import numpy as np
import pytest

from hopnewton.util.fields import check_numbers


@dataclass
class _Cfg:
    gain: float = 1.0
    offset: float = 0.0
    steps: int = 3
    enabled: bool = False
    name: str = "x"


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("offset", -1.0, "_Cfg.offset must be a non-negative finite number, got -1.0"),
        ("offset", float("nan"), "_Cfg.offset must be a non-negative finite number, got nan"),
        ("gain", 0.0, "_Cfg.gain must be a positive finite number, got 0.0"),
        ("gain", float("inf"), "_Cfg.gain must be a positive finite number, got inf"),
        ("steps", 0, "_Cfg.steps must be a positive finite number, got 0"),
        ("gain", np.float32(-2.0), "_Cfg.gain must be a positive finite number"),
    ],
)
def test_check_numbers_names_the_bad_field(field, value, message):
    cfg = _Cfg(**{field: value})
    with pytest.raises(ValueError, match=message.replace(".", r"\.")):
        check_numbers(cfg, positive=("gain", "steps"))


def test_check_numbers_passes_zero_where_allowed_and_skips_flags_and_text():
    check_numbers(_Cfg(offset=0.0, enabled=True, name="anything"), positive=("gain", "steps"))


def test_check_numbers_takes_the_prefix():
    with pytest.raises(ValueError, match=r"^curriculum\.offset must be a non-negative finite number, got -0\.5$"):
        check_numbers(_Cfg(offset=-0.5), prefix="curriculum")
