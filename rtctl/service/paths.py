"""Where a client may make the daemon write: one rule for every path a client can name.

A client of the control socket (or of any other operator interface: a web dashboard, ...) may be
anyone in the socket's group, while the daemon may run as root. So a client never gives a path,
only a plain *name*, and the daemon puts the file in a directory fixed by the configuration
(``telemetry.record_dir`` for recordings). The rule, checked by :func:`check_client_name`:

* 1 to :data:`MAX_NAME_CHARS` characters from ``A-Z a-z 0-9 . _ -``;
* not starting with ``.`` (no ``.``, ``..``, hidden files) and no ``/`` (no other directory);

:func:`resolve_client_path` joins a name checked so to its directory and checks that the result
is still directly inside it. The writer then creates the file with ``O_CREAT | O_EXCL | O_NOFOLLOW``
(never overwriting a file, never following a symlink planted under the name) and mode 0640 (less if
the umask takes more): see ``TelemetryWriter.start_recording(..., overwrite=False)``.
"""

from __future__ import annotations

import re
from pathlib import Path

__all__ = ["ClientPathError", "MAX_NAME_CHARS", "NAME_RULE", "check_client_name", "resolve_client_path"]

MAX_NAME_CHARS = 100
#: The rule in words, as a refusal gives it to the client.
NAME_RULE = (f"a plain name of 1 to {MAX_NAME_CHARS} characters from A-Z a-z 0-9 . _ - that does not start "
             "with '.' (no directories: the daemon chooses the directory)")
_NAME = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9._-]*")


class ClientPathError(ValueError):
    """A name a client gave breaks the path rule (the message gives the rule)."""


def check_client_name(name: object, what: str = "name") -> str:
    """``name`` if it is a plain name by :data:`NAME_RULE`; else :class:`ClientPathError` naming the rule."""
    if not isinstance(name, str):
        raise ClientPathError(f"{what} must be a string, got {type(name).__name__}")
    if not 1 <= len(name) <= MAX_NAME_CHARS or _NAME.fullmatch(name) is None:
        raise ClientPathError(f"{what} {name[:MAX_NAME_CHARS + 20]!r} refused: must be {NAME_RULE}")
    return name


def resolve_client_path(name: object, directory: str | Path, what: str = "name") -> Path:
    """The file ``directory/name`` for a client-given ``name`` (checked by :func:`check_client_name`).

    ``directory`` is made absolute (symlinks in it resolved: it is the operator's choice). Raises
    :class:`ClientPathError` if the name breaks the rule or the result is not directly in ``directory``.
    """
    plain = check_client_name(name, what)
    base = Path(directory).resolve()
    path = base / plain
    if path.parent != base:  # cannot happen for a name that passed the rule; kept as the invariant
        raise ClientPathError(f"{what} {plain!r} refused: resolves outside {base}")
    return path

