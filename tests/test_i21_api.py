"""Issue 21: the Python API as a newcomer finds it (``help(nestedctl)``, ``nestedctl.simulate``)."""

from __future__ import annotations

import inspect
import pydoc
import subprocess
import sys

import nestedctl


def test_simulate_is_the_api_function_with_its_signature() -> None:
    assert inspect.isfunction(nestedctl.simulate)
    assert list(inspect.signature(nestedctl.simulate).parameters) == ["spec", "system", "freq", "record_every"]
    assert "time series" in (nestedctl.simulate.__doc__ or "")


def test_the_batch_module_does_not_shadow_the_api_function() -> None:
    # importing the simulator's module (as the engine, the CLI and the tests do) leaves the name alone
    code = ("import nestedctl, nestedctl.batch, nestedctl.api, inspect; "
            "assert nestedctl.simulate is nestedctl.api.simulate, nestedctl.simulate; "
            "assert not hasattr(nestedctl.batch, '__call__') or not callable(nestedctl.batch)")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr


def test_help_lists_every_public_name() -> None:
    text = pydoc.render_doc(nestedctl, renderer=pydoc.plaintext)
    for name in ("simulate(", "sweep(", "nested_design(", "standard_design(", "class Spec", "class NestedDesign",
                 "class ConfigError"):
        assert name in text, name
