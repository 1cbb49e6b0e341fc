"""The public API: `import adaptive_tracking as at` gives what a user needs, cheaply."""

from __future__ import annotations

import subprocess
import sys

import adaptive_tracking as at


def test_every_public_name_resolves():
    for name in at.__all__:
        assert getattr(at, name) is not None, name
    for name in ("load", "PinocchioControlModel", "ABTTC", "AJAC", "ABTTCGains", "AJACGains",
                 "Measurement", "Reference", "OnlineController", "simulate", "Circle",
                 "PinocchioPlant", "PlantStepper", "ControlModel"):
        assert name in at.__all__
    assert at.controller_registry.names() == ("abttc", "ajac")


def test_import_is_cheap_and_lazy():
    code = ("import sys, adaptive_tracking as at; "
            "heavy = [m for m in ('numpy', 'pinocchio', 'scipy', 'matplotlib', 'meshcat') "
            "if m in sys.modules]; print(','.join(heavy))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_unknown_attribute_is_an_attribute_error():
    try:
        at.no_such_thing  # noqa: B018
    except AttributeError as error:
        assert "no_such_thing" in str(error)
    else:  # pragma: no cover
        raise AssertionError("no AttributeError")


def test_help_builds_the_parser_without_numpy():
    code = ("import sys, adaptive_tracking.cli as cli; cli.build_parser(); "
            "print(','.join(m for m in ('numpy', 'pinocchio', 'scipy') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_every_error_class_is_importable_from_the_package():
    """A user catches the library's errors as `at.<Name>`: every class exceptions.py defines."""
    import inspect

    import adaptive_tracking as at
    from adaptive_tracking import exceptions

    defined = sorted(name for name, value in vars(exceptions).items()
                     if inspect.isclass(value) and issubclass(value, BaseException)
                     and value.__module__ == exceptions.__name__)
    assert defined and [name for name in defined if name not in at.__all__] == []
    assert all(getattr(at, name) is getattr(exceptions, name) for name in defined)
