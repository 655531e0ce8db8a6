"""The one rename mechanism: an old name warns, names its replacement and returns the new object."""

from __future__ import annotations

import sys
import types

import pytest

from ev3drive import _deprecated


def test_an_old_attribute_warns_and_returns_the_new_object() -> None:
    getattr_ = _deprecated.aliases("ev3drive.old_place", {"old_name": "errors:check_positive"})
    with pytest.warns(DeprecationWarning, match=r"ev3drive\.old_place\.old_name is deprecated "
                      r"and will be removed in ev3drive 0\.3\.0; use "
                      r"ev3drive\.errors\.check_positive"):
        obj = getattr_("old_name")
    from ev3drive.errors import check_positive
    assert obj is check_positive


def test_an_unknown_attribute_is_an_attribute_error() -> None:
    getattr_ = _deprecated.aliases("ev3drive.old_place", {"old_name": "errors:check_positive"})
    with pytest.raises(AttributeError, match="has no attribute 'other'"):
        getattr_("other")


def test_a_moved_module_is_the_new_module() -> None:
    name = "ev3drive._test_moved_module"
    stub = types.ModuleType(name)
    sys.modules[name] = stub
    try:
        with pytest.warns(DeprecationWarning, match=r"module ev3drive\._test_moved_module is "
                          r"deprecated .* use module ev3drive\.errors"):
            _deprecated.moved_module(name, "ev3drive.errors")
        import ev3drive.errors
        assert sys.modules[name] is ev3drive.errors
    finally:
        sys.modules.pop(name, None)


@pytest.mark.parametrize(("module", "old", "new_module", "new"), [
    ("ev3drive.design.certify", "certify", "ev3drive.design.certify", "certify_box"),
    ("ev3drive.validate.certificate", "certify", "ev3drive.validate.certificate",
     "certify_population"),
    ("ev3drive.validate.verify", "verify", "ev3drive.validate.verify", "verify_controller"),
    ("ev3drive.validate.certificate", "PassRateMap", "ev3drive.validate.passmap", "PassRateMap"),
    ("ev3drive.validate.certificate", "open_client", "ev3drive.validate.runner", "open_client"),
    ("ev3drive.validate.certificate", "worst_case_n", "ev3drive.validate.bounds",
     "worst_case_n"),
    ("ev3drive", "certify", "ev3drive.design.certify", "certify_box"),
])
def test_the_renamed_certify_and_verify_names_warn(module: str, old: str, new_module: str,
                                                  new: str) -> None:
    import importlib

    mod = importlib.import_module(module)
    with pytest.warns(DeprecationWarning, match=rf"{module}\.{old} is deprecated .* use "
                      rf"{new_module}\.{new}$"):
        obj = getattr(mod, old)
    assert obj is getattr(importlib.import_module(new_module), new)
