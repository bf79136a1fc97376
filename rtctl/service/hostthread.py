"""The start and stop every host interface's reader thread shares (the UDP receiver,
:class:`~rtctl.service.hoststream.HostStreamReceiver`, and the serial line,
:class:`~rtctl.service.hostserial.SerialHostReader`): open on the first start, serve on a daemon
thread, stop by setting the event, joining, closing. A subclass supplies :meth:`open`,
:meth:`opened`, :meth:`close` and :meth:`serve_forever` (which returns once ``_stop`` is set)."""

from __future__ import annotations

import threading

__all__ = ["HostThread"]


class HostThread:
    #: The reader thread's name (ps, py-spy).
    THREAD_NAME = "rtctl-host"

    def __init__(self) -> None:
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def open(self) -> tuple:
        """Open the transport; its address (OSError naming it when it cannot be opened)."""
        raise NotImplementedError

    def opened(self) -> tuple | None:
        """The address of the open transport, None when it is not open."""
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError

    def serve_forever(self) -> None:
        raise NotImplementedError

    def start(self) -> tuple:
        addr = self.opened() or self.open()
        self._thread = threading.Thread(target=self.serve_forever, name=self.THREAD_NAME, daemon=True)
        self._thread.start()
        return addr

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        self.close()
