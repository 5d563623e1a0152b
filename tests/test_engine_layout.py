"""The kernel's Python↔C contract is written once (nestedctl/_engine_layout.py) and the C side agrees with it:
the generated header, the compiled kernel's own report, and a kernel built from another layout refused."""

from __future__ import annotations

import ctypes
import re
from pathlib import Path

import pytest

from nestedctl import _engine_layout, engine

PACKAGE = Path(engine.__file__).resolve().parent


def test_the_generated_header_is_the_python_side_s() -> None:
    header = PACKAGE / "_engine_layout.h"
    if not header.exists():  # pragma: no cover - an install from a wheel ships the kernel, not its headers
        pytest.skip("no nestedctl/_engine_layout.h beside the package (installed from a wheel)")
    assert header.read_text(encoding="utf-8") == _engine_layout.header()


def test_the_compiled_kernel_reports_the_python_side_s_layout() -> None:
    ints, reals, batch = engine.compiled_layout()
    assert dict(zip(_engine_layout.integers(), ints, strict=True)) == _engine_layout.integers()
    assert dict(zip(_engine_layout.reals(), reals, strict=True)) == _engine_layout.reals()
    # the batch structure: C's sizeof and offsetof of every field are ctypes' (the same fields, types and order)
    assert [f[0] for f in engine._CBatch._fields_] == [name for name, _, _ in _engine_layout.BATCH]
    assert batch == [ctypes.sizeof(engine._CBatch),
                     *(getattr(engine._CBatch, name).offset for name, _, _ in _engine_layout.BATCH)]
    assert engine.lanes() == _engine_layout.LANES
    assert engine.kernel().nc_abi() == engine.ABI == _engine_layout.ABI


def test_the_sizes_the_header_holds() -> None:
    ints = _engine_layout.integers()
    assert ints["N_LAYOUT"] == len(engine.LAYOUT) and ints["N_HW"] == len(engine.HW)
    assert ints["N_CARRY"] == ints["C_W"] + ints["N_CIN"]
    assert [ints[f"LY_{n.upper()}"] for n in engine.LAYOUT] == list(range(len(engine.LAYOUT)))
    assert [ints[f"HW_{n.upper()}"] for n in engine.HW] == list(range(len(engine.HW)))
    assert {n: ints[f"VEL_{n.upper()}"] for n in engine.VEL_CODES} == engine.VEL_CODES
    assert ints["NC_LANES"] >= ints["NC_NARROW"] >= 1


def test_engine_s_names_are_the_layout_module_s() -> None:
    for name in (*_engine_layout.integers(), *_engine_layout.reals(), "LAYOUT", "HW", "VEL_CODES", "BATCH"):
        name = {"NC_ABI": "ABI", "NC_LANES": "LANES", "NC_NARROW": "NARROW"}.get(name, name)
        if name.startswith(("LY_", "HW_", "VEL_")) or name == "LANES":
            continue  # the header's names for LAYOUT, HW and VEL_CODES entries; engine asks the kernel its lanes
        assert getattr(engine, name) is getattr(_engine_layout, name), name


def test_the_c_source_defines_none_of_the_layout_itself() -> None:
    source = (PACKAGE / "_engine.c").read_text(encoding="utf-8")
    assert '#include "_engine_layout.h"' in source
    for name in (*_engine_layout.integers(), *_engine_layout.reals(), "nc_batch"):
        assert not re.search(rf"#define\s+{name}\b", source), name
    assert "typedef struct {\n    int64_t n_runs;" not in source  # nc_batch comes from the header


def test_a_kernel_built_from_another_layout_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    engine.kernel()
    monkeypatch.setattr(engine, "_lib", [])
    monkeypatch.setattr(_engine_layout, "NX", _engine_layout.NX + 1)
    with pytest.raises(engine.KernelMissingError,
                       match=rf"out of date \(its layout differs from this source's: NX {engine.NX}, this source's "
                             rf"{engine.NX + 1}\); reinstall nestedctl to rebuild it: pip install -e \.$"):
        engine.kernel()
