"""sitl.errors: every error the SITL raises on purpose has the one root, SitlError."""

from __future__ import annotations

import importlib
import inspect
import pkgutil

import sitl
from sitl.errors import SitlError


def test_every_exception_class_defined_in_sitl_derives_from_sitl_error():
    found = []
    for info in pkgutil.walk_packages(sitl.__path__, "sitl."):
        module = importlib.import_module(info.name)
        for _, cls in inspect.getmembers(module, inspect.isclass):
            if issubclass(cls, BaseException) and cls.__module__ == module.__name__:
                found.append(cls)
    assert SitlError in found and len(found) > 8
    assert [cls for cls in found if not issubclass(cls, SitlError)] == []


def test_sitl_error_is_no_builtin_error_so_a_cli_catching_it_catches_only_ours():
    assert SitlError.__bases__ == (Exception,)
    assert not issubclass(SitlError, (ValueError, RuntimeError, OSError))
