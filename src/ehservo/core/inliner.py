"""Compile-time fix for numba's ``inline="always"``: copy a callee's IR in one pass, not per block.

numba inlines an ``inline="always"`` function by copying its IR
(``numba.core.inline_closurecall.InlineWorker.inline_ir``, nested ``copy_ir``), and it
deep-copies every block *separately*. Each block's variables point to the function's
scope, which holds every variable of the function, so each block's copy copies the whole
scope again: the cost grows with blocks x variables, for every call site. The bench's
right-hand side (``model/bench_equations._derivs``: its helpers inlined, hundreds of
blocks and thousands of variables) is inlined four times per RK4 step, seven times per
DP54 step, and most of the compile time of ``bench.bench_step`` went into these copies
(a cProfile of ``_rk4_call``'s compilation: 39 of 52 s in ``copy.deepcopy``;
docs/performance.md, "Compilation"; numba issues 8989 and 9204 describe the same cost).

``install()`` (called by ``ehservo.model`` and ``ehservo.control``) arranges for ``apply()``
to run when numba first compiles something in the process (numba's ``numba:compile`` event;
a kernel loaded from the disk cache does not compile, so a warm run does not pay the
import of numba's inliner, 0.08 s). Two more costs of the same kind, in the same function: ``inline_ir`` copies the callee's
IR a second time, only to return an unmutated copy that both of numba's callers discard
(it now returns the IR it was given, which it never mutates); and ``inline_function`` runs
numba's whole untyped pipeline on the callee at every call site (``run_untyped_passes``),
recursively for the callee's own inlined helpers. ``run_untyped_passes`` now keeps the IR
of each (function, compiler flags, contexts) and hands out a shallow copy with a fresh
function identity (the inlined variables' names stay unique), which ``inline_ir`` copies
before it mutates anything. A caller with ``locals`` type annotations runs the pipeline
as before. The kept IR holds the callee's globals as they were at its first inlining, as
numba's own compiled functions do.

``apply()`` rebuilds ``inline_ir`` from numba's own source with these edits. The inlined
IR is the same statements with the same variables, so the compiled code and its results
are unchanged (``tests/test_inliner.py`` checks the patch; the bitwise C reference check
and the study's numbers check the kernels). If numba's ``inline_ir`` no longer contains
the expected lines (another numba version), nothing is patched: compilation is then
slower, never different.

``install()`` (called by ``ehservo.model`` and ``ehservo.control``) arranges for ``apply()``
to run when numba first compiles something in the process (numba's ``numba:compile`` event;
a kernel loaded from the disk cache does not compile, so a warm run does not pay the
import of numba's inliner, 0.08 s).
"""

from __future__ import annotations

import copy
import inspect
import textwrap

__all__ = ["apply", "applied", "install"]

#: numba's per-block copy (numba 0.58-0.68), and its replacement
_PER_BLOCK = """\
        def copy_ir(the_ir):
            kernel_copy = the_ir.copy()
            kernel_copy.blocks = {}
            for block_label, block in the_ir.blocks.items():
                new_block = copy.deepcopy(the_ir.blocks[block_label])
                kernel_copy.blocks[block_label] = new_block
            return kernel_copy
"""
_ONE_PASS = """\
        def copy_ir(the_ir):
            kernel_copy = the_ir.copy()
            kernel_copy.blocks = copy.deepcopy(the_ir.blocks)  # one memo: the scope copied once
            return kernel_copy
            # (ehservo.core.inliner: one deepcopy for all the blocks; these
            # comment lines keep the line count of numba's source, so that a
            # traceback names numba's lines)
"""
#: the second copy, returned unmutated and discarded by numba's callers: the input is returned
_COPIES = ("        callee_ir = copy_ir(callee_ir)\n",
           "        callee_ir_original = copy_ir(callee_ir)\n")
_NO_SECOND_COPY = ("        callee_ir_original, callee_ir = callee_ir, copy_ir(callee_ir)\n",
                   "        # (callee_ir_original: the input, never mutated here; ehservo.core.inliner)\n")
_MARK = "_ehservo_one_pass_copy"


def applied() -> bool:
    """Whether numba's inliner copies callee IR in one pass (``apply`` succeeded)."""
    from numba.core.inline_closurecall import InlineWorker

    return getattr(InlineWorker.inline_ir, _MARK, False)


def _patched_source(source: str) -> str | None:
    """``inline_ir``'s source (a method's, indented) with the edits, dedented; None if it does
    not hold each expected line exactly once."""
    if any(source.count(text) != 1 for text in (_PER_BLOCK, *_COPIES)):
        return None
    source = source.replace(_PER_BLOCK, _ONE_PASS)
    for old, new in zip(_COPIES, _NO_SECOND_COPY):
        source = source.replace(old, new)
    return textwrap.dedent(source)


def apply() -> bool:
    """Patch ``InlineWorker.inline_ir`` (idempotent); return whether it is patched."""
    from numba.core import inline_closurecall
    from numba.core.inline_closurecall import InlineWorker

    if applied():
        return True
    try:
        lines, first = inspect.getsourcelines(InlineWorker.inline_ir)
    except (OSError, TypeError):  # pragma: no cover - no source (a frozen install)
        return False
    source = _patched_source("".join(lines))
    if source is None:
        return False
    namespace: dict = {}
    code = compile("\n" * (first - 1) + source, inline_closurecall.__file__, "exec")  # numba's line numbers
    exec(code, vars(inline_closurecall), namespace)  # numba's module globals: copy, ir, ...
    patched = namespace["inline_ir"]
    patched.__doc__ = InlineWorker.inline_ir.__doc__
    setattr(patched, _MARK, True)
    InlineWorker.inline_ir = patched
    InlineWorker.run_untyped_passes = _kept(InlineWorker.run_untyped_passes)
    return True


#: callee IR by (function, its code, enable_ssa, the caller's flags, contexts)
_CALLEE_IR: dict = {}


def _kept(run_untyped_passes):
    """``InlineWorker.run_untyped_passes`` keeping each callee's IR (see the module docstring)."""

    def kept(self, func, enable_ssa=False):
        if self.locals:  # the caller's type annotations reach the callee's pipeline: not shared
            return run_untyped_passes(self, func, enable_ssa)
        self.flags.enable_ssa = enable_ssa  # as numba's: the flags are the caller's, and shared
        flags = tuple(sorted((k, repr(v)) for k, v in self.flags.values().items()))
        key = (func, func.__code__, enable_ssa, flags, self.typingctx, self.targetctx)
        func_ir = _CALLEE_IR.get(key)
        if func_ir is None:
            func_ir = _CALLEE_IR[key] = run_untyped_passes(self, func, enable_ssa)
        out = copy.copy(func_ir)  # the blocks are shared: inline_ir copies them before mutating
        out.func_id = func_ir.func_id.derive()  # fresh unique name: inlined variables stay distinct
        return out

    kept.__doc__ = run_untyped_passes.__doc__
    return kept


_installed = False


def install() -> None:
    """Run ``apply()`` on numba's first compilation in this process (idempotent, cheap)."""
    global _installed
    if _installed:
        return
    from numba.core import event

    class _OnFirstCompile(event.Listener):
        done = False

        def on_start(self, ev: event.Event) -> None:
            if not self.done:
                self.done = True
                apply()

        def on_end(self, ev: event.Event) -> None:
            pass

    event.register("numba:compile", _OnFirstCompile())
    _installed = True
