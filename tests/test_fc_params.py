"""sitl.fc.params: PX4's parameter names, defaults and what PARAM_SET refuses."""

import math

import pytest

from sitl.fc.params import FAILSAFE_PARAMS, PARAM_SPECS, param_refusal

DEFAULTS = {name: spec.default for name, spec in PARAM_SPECS.items()}


def test_every_default_lies_in_its_own_range():
    for name, spec in PARAM_SPECS.items():
        assert spec.lo <= spec.default <= spec.hi, name
        assert param_refusal(DEFAULTS, name, spec.default, armed=True) is None, name


def test_an_unknown_name_or_a_value_out_of_range_is_refused_by_name():
    assert param_refusal(DEFAULTS, "NO_SUCH", 1.0, armed=False) == "unknown parameter NO_SUCH"
    spec = PARAM_SPECS["MPC_LAND_SPEED"]
    for value in (spec.lo - 0.01, spec.hi + 0.01, math.nan, math.inf):
        reason = param_refusal(DEFAULTS, "MPC_LAND_SPEED", value, armed=False)
        assert reason is not None and reason.startswith("MPC_LAND_SPEED must be in [0.1, 3]")


@pytest.mark.parametrize("name", sorted(FAILSAFE_PARAMS))
def test_a_failsafe_timeout_may_be_lowered_but_not_raised_while_armed(name):
    now = DEFAULTS[name]
    spec = PARAM_SPECS[name]
    higher, lower = min(now * 2.0, spec.hi), max(now / 2.0, spec.lo)
    assert param_refusal(DEFAULTS, name, higher, armed=False) is None
    assert param_refusal(DEFAULTS, name, lower, armed=True) is None
    reason = param_refusal(DEFAULTS, name, higher, armed=True)
    assert reason is not None and "cannot be raised while armed" in reason
