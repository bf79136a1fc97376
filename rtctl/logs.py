"""Logging for every rtctl command: one structlog setup, with stdlib logging routed through it.

:func:`setup` (called once by the CLI entry) configures structlog for the whole process and puts
one handler on the stdlib root logger whose records (python-can, numba, ``warnings``) are rendered
by the same processors, at WARNING and above by default. :func:`stream_logger` gives a logger on
another stream (the executive's events on stdout) with the same rendering.

The renderer depends on where a stream goes:

* a terminal: structlog's console renderer;
* the systemd journal (``$JOURNAL_STREAM`` names this stream's device and inode, as systemd sets it
  for ``StandardOutput=journal``): each line begins with its syslog priority ``<N>`` (sd-daemon(3):
  journald strips the prefix and stores ``PRIORITY=N``, so ``journalctl -p warning -u rtctl`` shows
  warnings, errors and faults), then the JSON (or logfmt) record. The prefix needs no library and
  keeps each line whole on the one stream the unit already has; the native journal protocol would
  need python-systemd (a C extension built against libsystemd) for no field we need;
* anything else (a pipe, a file): JSON lines, or logfmt ``key=value`` with ``json_output=False``.
"""

from __future__ import annotations

import logging
import os
import sys
from collections.abc import Mapping
from typing import Any

import structlog

__all__ = ["setup", "stream_logger", "on_journal", "PRIORITY"]

#: structlog / stdlib level name -> syslog priority (journald's PRIORITY field).
PRIORITY = {"critical": 2, "exception": 3, "error": 3, "warning": 4, "warn": 4, "info": 6, "debug": 7,
            "notset": 7}


def on_journal(stream: Any, environ: Mapping[str, str] | None = None) -> bool:
    """Whether ``stream`` is the journal stream systemd connected (``$JOURNAL_STREAM`` = ``dev:inode``)."""
    value = (os.environ if environ is None else environ).get("JOURNAL_STREAM", "")
    try:
        dev, ino = (int(x) for x in value.split(":"))
        st = os.fstat(stream.fileno())
    except (ValueError, OSError, AttributeError):
        return False
    return (st.st_dev, st.st_ino) == (dev, ino)


def _isatty(stream: Any) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


class _JournalPriority:
    """Wraps a renderer: ``<N>`` (the record's syslog priority) before its line."""

    def __init__(self, renderer: Any) -> None:
        self.renderer = renderer

    def __call__(self, logger: Any, method_name: str, event_dict: dict[str, Any]) -> str:
        level = str(event_dict.get("level", method_name)).lower()
        return f"<{PRIORITY.get(level, 6)}>{self.renderer(logger, method_name, event_dict)}"


def _renderer(stream: Any, json_output: bool, environ: Mapping[str, str] | None) -> Any:
    if on_journal(stream, environ):
        inner = structlog.processors.JSONRenderer() if json_output else structlog.processors.LogfmtRenderer()
        return _JournalPriority(inner)
    if _isatty(stream):
        env = os.environ if environ is None else environ
        return structlog.dev.ConsoleRenderer(colors="NO_COLOR" not in env)
    return structlog.processors.JSONRenderer() if json_output else structlog.processors.LogfmtRenderer()


_PRE_CHAIN = [structlog.processors.add_log_level, structlog.processors.TimeStamper(fmt="iso", utc=True)]


def stream_logger(stream: Any, *, json_output: bool = True, name: str = "rtctl",
                  environ: Mapping[str, str] | None = None) -> Any:
    """A structlog logger writing to ``stream``, rendered for where it goes (see the module doc)."""
    processors = [*_PRE_CHAIN, structlog.processors.format_exc_info, _renderer(stream, json_output, environ)]
    return structlog.wrap_logger(structlog.PrintLogger(stream), processors=processors).bind(logger=name)


class _StderrHandler(logging.StreamHandler):
    """A stream handler on whatever ``sys.stderr`` is when a record comes (not when it was made)."""

    @property  # type: ignore[override]
    def stream(self) -> Any:
        return sys.stderr

    @stream.setter
    def stream(self, value: Any) -> None:
        pass


class _StderrLogger(structlog.PrintLogger):
    def __init__(self) -> None:
        super().__init__(sys.stderr)


def _add_logger_name(logger: Any, method_name: str, event_dict: dict[str, Any]) -> dict[str, Any]:
    record = event_dict.get("_record")
    if record is not None:
        event_dict.setdefault("logger", record.name)
    return event_dict


def setup(*, level: int = logging.WARNING, json_output: bool = True, environ: Mapping[str, str] | None = None) -> None:
    """Configure structlog and the stdlib root logger for this process (stderr); idempotent."""
    renderer = _renderer(sys.stderr, json_output, environ)
    structlog.configure(processors=[*_PRE_CHAIN, structlog.processors.format_exc_info, renderer],
                        logger_factory=lambda *args: _StderrLogger(), cache_logger_on_first_use=False)
    formatter = structlog.stdlib.ProcessorFormatter(
        processors=[structlog.stdlib.ProcessorFormatter.remove_processors_meta, renderer],
        foreign_pre_chain=[*_PRE_CHAIN, _add_logger_name])
    root = logging.getLogger()
    for h in list(root.handlers):
        if isinstance(h, _StderrHandler):
            root.removeHandler(h)
    handler = _StderrHandler()
    handler.setFormatter(formatter)
    root.addHandler(handler)
    root.setLevel(level)
    logging.captureWarnings(True)  # numba's performance warnings and the like, as WARNING records
