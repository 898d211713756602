"""companion.arguments: range-checked option types, one usage line per bad value."""

import argparse
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from companion import arguments


@given(st.floats(allow_nan=False, allow_infinity=False, min_value=1e-300))
def test_positive_takes_every_finite_number_above_zero_back_unchanged(value):
    assert arguments.positive(repr(value)) == value


@pytest.mark.parametrize("text", ["0", "-1", "nan", "inf", "-inf", "one"])
def test_positive_refuses_zero_negatives_non_finite_and_words(text):
    with pytest.raises(argparse.ArgumentTypeError, match="must be a finite number > 0, got"):
        arguments.positive(text)


def test_bounds_are_inclusive_where_they_say_so():
    assert arguments.non_negative("0") == 0.0
    assert arguments.param_error("10") == 10.0
    with pytest.raises(argparse.ArgumentTypeError, match=r"> -1 and <= 10"):
        arguments.param_error("-1")
    assert math.isclose(arguments.param_error("-0.99"), -0.99)


def test_integers_refuse_fractions_and_out_of_range_values():
    assert arguments.port("14540") == 14540
    assert arguments.seed(str(arguments.MAX_SEED)) == arguments.MAX_SEED
    for parse, text in ((arguments.port, "0"), (arguments.port, "65536"), (arguments.seed, "-1"),
                        (arguments.port, "1.5")):  # fmt: skip
        with pytest.raises(argparse.ArgumentTypeError, match="must be an integer"):
            parse(text)


def test_a_parser_turns_a_bad_value_into_its_usage_error_naming_the_option(capsys):
    parser = argparse.ArgumentParser(prog="x")
    parser.add_argument("--duration", type=arguments.positive)
    with pytest.raises(SystemExit) as info:
        parser.parse_args(["--duration", "-3"])
    assert info.value.code == 2
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert last == "x: error: argument --duration: must be a finite number > 0, got '-3'"
