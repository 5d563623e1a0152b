"""The catalog is the one place the architectures, the discretization methods and the run constants
are written: no other module of the package spells them out again."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from nestedctl import catalog, fit
from nestedctl.charts import PARAM_UNITS
from nestedctl.schema import Spec
from nestedctl.spec import KINDS

PACKAGE = Path(catalog.__file__).parent

#: Tuples the catalog defines whose copies elsewhere were the duplicates this module replaced.
DEFINED_ONCE = {
    "architectures": catalog.ARCHITECTURES,
    "methods": catalog.METHODS,
    "velocity modes": catalog.VELOCITY_MODES,
    "friction sites": catalog.FRICTION_SITES,
    "paper frequencies": catalog.PAPER_FREQS,
}


def _tuple_literals(tree: ast.AST) -> list[tuple[object, ...]]:
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Tuple | ast.List) and node.elts and all(isinstance(e, ast.Constant) for e in node.elts):
            out.append(tuple(e.value for e in node.elts))  # type: ignore[attr-defined]
    return out


@pytest.mark.parametrize("what", sorted(DEFINED_ONCE))
def test_no_module_but_the_catalog_spells_it_out(what: str) -> None:
    wanted = set(DEFINED_ONCE[what])
    copies = [path.name for path in sorted(PACKAGE.glob("*.py")) if path.name != "catalog.py"
              for lit in _tuple_literals(ast.parse(path.read_text(encoding="utf-8")))
              if len(lit) == len(wanted) and set(lit) == wanted]
    assert copies == [], f"{what} written again in {copies}: import them from nestedctl.catalog"


def test_the_records_agree_with_the_derived_tables() -> None:
    assert catalog.ARCHITECTURES == ("standard", "nested-measured", "nested-observer", "nested-reduced")
    assert catalog.ARCHITECTURES[1:] == catalog.NESTED
    assert all(catalog.CONTROLLER_STATES[a][0] == "xa" for a in catalog.ARCHITECTURES)
    assert catalog.MAX_CONTROLLER_STATES == 4
    assert len({a.colour for a in catalog.ARCHITECTURE_RECORDS}) == len(catalog.ARCHITECTURES)


def test_the_units_and_the_kinds_name_the_same_spec_keys() -> None:
    """charts.PARAM_UNITS (the unit on a swept key's axis) and spec.KINDS (the check of a drawn value) are
    keyed by spec keys: each names a key the spec has, and every key with a kind has a unit, so that a
    swept key's axis never loses its unit to a stale name."""
    keys = set(fit.spec_keys(Spec()))
    assert sorted(set(PARAM_UNITS) - keys) == []
    assert sorted(set(KINDS) - keys) == []
    assert sorted(set(KINDS) - set(PARAM_UNITS)) == []
