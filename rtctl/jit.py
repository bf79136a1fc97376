"""Calling numba kernels on the 1 kHz path without the dispatcher's per-call type resolution.

A numba dispatcher works out the type of every argument on every call (about 50 ns an array here)
before it calls the compiled code: a kernel that takes twenty-six arrays pays more than a microsecond
for that alone, each cycle. :func:`bound` returns the compiled entry point of one signature, which
skips it. The entry point does not check its arguments' types: an array of another dtype, number of
dimensions or layout is read as if it had the bound one. So a bound kernel is only for a call site
that passes the same arrays it was bound with (owned, preallocated, never rebound) and scalars of the
same kinds; anything else calls the dispatcher.
"""

from __future__ import annotations

from typing import Any, Callable

import numba

__all__ = ["bound"]


def bound(kernel: Any, *args: Any) -> Callable[..., Any]:
    """The compiled entry point of numba ``kernel`` for the types of ``args`` (the arrays and
    scalars the call site will pass; the kernel is compiled, or loaded from its cache, not run).
    A plain function (numba's JIT disabled) comes back as it is."""
    compile_ = getattr(kernel, "compile", None)
    if compile_ is None:
        return kernel
    return compile_(tuple(numba.typeof(a) for a in args))
