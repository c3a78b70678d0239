"""Every kernel says whether LLVM inlines it, and a draw has one compiled copy for every stream.

numba hands ``forceinline`` down to a kernel that it first compiles from inside an inlined one,
so an unmarked kernel would be inlined or not depending on which caller compiled it first (and
the numba cache would keep that choice). The checker reads the decorators from the source, so
the last test can feed it a bad one.
"""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np

from neurotrack import load_scenario, simulate
from neurotrack.rng import _normal_tail, next_double, next_uint64, standard_normal
from neurotrack.sensors import draw_normals, draw_uniforms

SRC = Path(__file__).resolve().parents[1] / "src" / "neurotrack"


def unmarked_kernels(source: str, name: str) -> list[str]:
    """``name:line function`` of each ``@njit(...)`` in ``source`` without ``forceinline``."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if not isinstance(node, ast.FunctionDef):
            continue
        for deco in node.decorator_list:
            call = deco if isinstance(deco, ast.Call) else None
            target = call.func if call is not None else deco
            if not (isinstance(target, ast.Name) and target.id == "njit"):
                continue
            if call is None or not any(k.arg == "forceinline" for k in call.keywords):
                found.append(f"{name}:{node.lineno} {node.name}")
    return found


def test_every_kernel_says_whether_it_is_inlined():
    missing = []
    for path in sorted(SRC.rglob("*.py")):
        missing += unmarked_kernels(path.read_text(), str(path.relative_to(SRC)))
    assert not missing, "kernels without forceinline=True/False:\n" + "\n".join(missing)


def test_the_checker_finds_an_unmarked_kernel():
    source = (
        "@njit(cache=True)\ndef a(x):\n    return x\n\n"
        "@njit\ndef b(x):\n    return x\n\n"
        "@njit(cache=True, forceinline=False)\ndef c(x):\n    return x\n"
    )
    assert unmarked_kernels(source, "m.py") == ["m.py:2 a", "m.py:6 b"]


def test_each_draw_has_one_compiled_copy_for_every_stream():
    # The loop names its streams by constants; without an explicit signature numba compiles a
    # draw once per constant (nine copies of next_uint64 for the report loop).
    simulate(load_scenario("faults", overrides={"sim.duration": 1.0}))
    states = np.zeros((12, 4), dtype=np.uint64)
    states[:, 2:] = 1
    next_double(states, 3)  # a Python int, a non-constant stream: the same copy
    for kernel in (next_uint64, next_double, standard_normal, _normal_tail):
        assert len(kernel.overloads) == 1, kernel.py_func.__name__
    for kernel in (draw_normals, draw_uniforms):
        assert len(kernel.overloads) == 1, kernel.py_func.__name__
