"""Host protocols: one module each, one registry. An adapter only translates bytes to one
:class:`HostCommand` and a :class:`HostStatus` to bytes (architecture.md, "The edges").

A new protocol: a :class:`HostAdapter` subclass in its own module here, one entry in
:data:`PROTOCOLS`, its name in ``service.host.protocol``'s choices, a document, and the contract
tests (tests/test_service_hosts.py) run on it.
"""

from __future__ import annotations

from .base import HostAdapter
from .command import DOF, LENGTH, MDA, Effects, HostCommand, HostStatus
from .moog2000e import Moog2000EAdapter
from .moogmbe import MoogMBEAdapter
from .rtctl import RtctlAdapter
from .template import TemplateAdapter

__all__ = ["PROTOCOLS", "HostAdapter", "HostCommand", "HostStatus", "Effects", "DOF", "LENGTH", "MDA"]

#: ``service.host.protocol`` → its adapter.
PROTOCOLS: dict[str, type[HostAdapter]] = {
    "rtctl": RtctlAdapter,
    "moog-2000e": Moog2000EAdapter,
    "moog-mbe": MoogMBEAdapter,
    "template": TemplateAdapter,
}
