"""Offline-only dependencies (the ``offline`` extra: matplotlib, tqdm, cantools).

The rig install (``pip install rtctl``) leaves them out; the commands that need them call
:func:`require` before they start work, so a missing one is one clear line (exit 2), not an
ImportError after a run.
"""

from __future__ import annotations

import importlib.util

__all__ = ["EXTRA", "require"]

EXTRA = "offline"


def require(module: str, purpose: str, alternative: str = "") -> None:
    """UsageError unless ``module`` can be imported; the message names the extra (and ``alternative``,
    an option that does without it)."""
    try:
        found = importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):     # a module set to None in sys.modules, or a broken install
        found = False
    if not found:
        from rtctl.cli import UsageError

        other = f", or {alternative}" if alternative else ""
        raise UsageError(f"{purpose} needs {module}, which the rig install leaves out: "
                         f"pip install 'rtctl[{EXTRA}]'{other}")
