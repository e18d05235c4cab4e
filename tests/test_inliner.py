"""ehservo.core.inliner: numba's inline="always" with one IR copy per call site and the callee's IR kept.

The patched inliner must compile the same code: functions that inline one helper at several
call sites (branches, a loop, a nested inlined helper, the same local names) return exactly
what the same Python functions compute (IEEE arithmetic, no fast-math: bit for bit).
"""

from __future__ import annotations

import inspect
import math
from types import SimpleNamespace

from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit

from ehservo.core import inliner


@njit(inline="always")
def _leaf(a, b):
    if a > b:
        t = a - 0.5 * b
    elif a < -b:
        t = a * b + 1.0
    else:
        t = math.sqrt(abs(a) + 1.0)
    return t


@njit(inline="always")
def _middle(a, b, n):
    t = 0.0
    for i in range(n):
        t += _leaf(a + i, b) - _leaf(b, a - i)  # the same helper twice in one body
    return t


@njit
def _outer(a, b, n):
    t = _middle(a, b, n)
    u = _middle(b, a, n + 1)  # the same nested helper at a second site
    if t > u:
        return t - _leaf(u, t)
    return u * _leaf(t, u)


def test_the_patch_applies_to_the_installed_numba_and_is_idempotent():
    assert inliner.apply() is True
    assert inliner.applied()
    assert inliner.apply() is True
    from numba.core.inline_closurecall import InlineWorker

    assert InlineWorker.run_untyped_passes.__name__ == "kept"  # the callee IR is kept
    names = InlineWorker.inline_ir.__code__.co_consts
    copy_ir = next(c for c in names if getattr(c, "co_name", "") == "copy_ir")
    assert "items" not in copy_ir.co_names  # one deepcopy, no loop over the blocks


def test_an_unexpected_numba_source_is_left_alone():
    assert inliner._patched_source("def inline_ir(self):\n    return None\n") is None
    from numba.core import inline_closurecall

    original = inspect.getsource(inline_closurecall)
    start = original.index("    def inline_ir(")
    end = original.index("    def inline_function(")
    patched = inliner._patched_source(original[start:end])
    assert patched is not None and "copy.deepcopy(the_ir.blocks)" in patched
    assert "for block_label" not in patched and patched.count("copy_ir(") == 2  # its def, one copy


@settings(max_examples=60, deadline=None)
@given(st.floats(-50, 50), st.floats(-50, 50), st.integers(0, 6))
def test_inlined_code_computes_what_python_computes(a, b, n):
    inliner.apply()
    assert _outer(a, b, n) == _outer.py_func(a, b, n) or (
        math.isnan(_outer(a, b, n)) and math.isnan(_outer.py_func(a, b, n)))


def test_kept_callee_ir_is_handed_out_with_a_fresh_identity():
    from numba.core.compiler import Flags, run_frontend

    calls = []

    def run_untyped_passes(worker, func, enable_ssa=False):
        calls.append(func)
        return run_frontend(func)

    kept = inliner._kept(run_untyped_passes)
    worker = SimpleNamespace(locals={}, flags=Flags(), typingctx=object(), targetctx=object())
    one = kept(worker, _leaf.py_func)
    two = kept(worker, _leaf.py_func)
    assert calls == [_leaf.py_func]  # the pipeline ran once
    assert one.func_id.unique_name != two.func_id.unique_name  # inlined variable names stay unique
    assert one.blocks is two.blocks  # shared and never mutated: inline_ir copies them first
    kept(worker, _middle.py_func)
    worker.flags.nrt = not worker.flags.nrt  # other flags: the pipeline runs again
    kept(worker, _leaf.py_func)
    annotated = SimpleNamespace(locals={"t": "float64"}, flags=Flags(), typingctx=worker.typingctx,
                                targetctx=worker.targetctx)
    kept(annotated, _leaf.py_func)  # a caller's type annotations: never shared
    kept(annotated, _leaf.py_func)
    assert calls == [_leaf.py_func, _middle.py_func] + [_leaf.py_func] * 3


def test_the_patched_source_keeps_numbas_line_numbers():
    assert inliner._ONE_PASS.count("\n") == inliner._PER_BLOCK.count("\n")
    assert all(a.count("\n") == b.count("\n") for a, b in zip(inliner._COPIES, inliner._NO_SECOND_COPY))
