"""The operator's safety steps: arming needs a typed yes."""

import io

import pytest

from bench.arming import confirm_arming
from bench.errors import ArmingRefusedError


def test_arming_needs_a_typed_yes():
    err = io.StringIO()
    with pytest.raises(ArmingRefusedError, match="not confirmed"):
        confirm_arming(False, io.StringIO("y\n"), err)
    assert "type yes" in err.getvalue()
    confirm_arming(False, io.StringIO("yes\n"), io.StringIO())
    confirm_arming(True, io.StringIO(""), io.StringIO())
