"""Reading untrusted files in a worker process, each call with a time limit.

libhdf5 can loop forever on a corrupted file (8 bytes flipped in a task file's global heap made the read of
``data.attrs["problem_info"]`` spin, deaf to SIGINT), or crash the process outright. Neither can be stopped
from inside the process that reads, so the readers of users' files run in a child process: each call gets
``timeout_s``; past it the child is killed (SIGKILL) and the call raises :class:`ReadAborted`, whose message
says what happened, for the caller to turn into a one-line error naming the file, demo and key. The next call
starts a fresh child. A child that dies on its own (a segfault) raises the same.

Calls are module-level functions; arguments, results and the errors they raise are pickled. Children are forked
from multiprocessing's fork server, a clean process that has imported the readers (:data:`PRELOAD`) and opened
nothing: no open HDF5 file or thread of the caller is inherited, and a fresh child costs milliseconds, not the
second a ``spawn`` takes. Objects a sequence of calls shares (an open file) live in the child's :func:`cached` store.
The child says it is ready before the first call: one that dies before (most often because it imported, again, a
caller's script that has no ``if __name__ == "__main__":`` guard) is :class:`ReaderNotStarted`, not a file's fault.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import signal
import traceback
from typing import Any, Callable, Dict, Optional

from kw.errors import InputError

log = logging.getLogger(__name__)
_store: Dict[Any, Any] = {}  # the child's shared objects (open files), by key
PRELOAD = ["kw.readers.libero"]  # imported once by the fork server, so each child starts with them


class ReadAborted(Exception):
    """A guarded call did not return: it ran past its limit, or its process died. ``problem`` is a phrase for
    an error message (``"reading did not finish within 60 s ..."``)."""

    def __init__(self, problem: str):
        self.problem = problem
        super().__init__(problem)


class ReaderNotStarted(InputError):
    """The reader process died before it was ready: no file was read."""


def cached(key: Any, make: Callable[[], Any]) -> Any:
    """The object stored under ``key`` in this process, made (and kept) on first use. Objects with ``close()``
    are closed by :func:`forget`."""
    if key not in _store:
        _store[key] = make()
    return _store[key]


def forget(key: Any = None) -> None:
    """Close and drop the object under ``key`` (every object when None)."""
    for k in [key] if key is not None else list(_store):
        obj = _store.pop(k, None)
        if hasattr(obj, "close"):
            obj.close()


def _serve(conn) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle; it then stops this process
    conn.send("ready")  # bootstrapped (the caller's main module imported again, where it has one)
    while True:
        try:
            message = conn.recv()
        except EOFError:
            return
        if message is None:
            return
        fn, args, kwargs = message
        try:
            reply = ("ok", fn(*args, **kwargs))
        except Exception as err:  # noqa: BLE001 (sent back and raised there)
            reply = ("error", err, traceback.format_exc())
        try:
            conn.send(reply)
        except Exception:  # noqa: BLE001 (an unpicklable result or error: say so in text)
            conn.send(("error", None, traceback.format_exc()))


class GuardedWorker:
    """A child process that runs one call at a time, each within ``timeout_s`` seconds (a context manager)."""

    def __init__(self, timeout_s: float):
        if not timeout_s > 0:
            raise ValueError(f"timeout_s={timeout_s}: must be > 0")
        self.timeout_s = timeout_s
        self._process: Optional[mp.Process] = None
        self._conn = None

    def _start(self) -> None:
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload(PRELOAD)  # takes effect when the server starts (once per process)
        conn, child = ctx.Pipe()
        process = ctx.Process(target=_serve, args=(child,), daemon=True, name="kw-guarded-reader")
        process.start()  # kept only once started: stop() must not join a process that never was
        child.close()
        self._process, self._conn = process, conn
        try:
            started = conn.poll(self.timeout_s) and conn.recv() == "ready"
        except (EOFError, OSError):
            started = False
        if not started:
            code = self.stop()
            raise ReaderNotStarted(
                f"the reader process could not start (exit status {code}; its own error is printed above): most "
                'often a script that calls kw without `if __name__ == "__main__":` around its top level '
                "(multiprocessing imports the script again in the reader process)"
            )

    @property
    def running(self) -> bool:
        """Whether a child is up (it is not after a call was aborted, until the next call starts one)."""
        return self._process is not None and self._process.is_alive()

    def call(self, fn: Callable, *args, **kwargs) -> Any:
        """``fn(*args, **kwargs)`` in the child; its exceptions are raised here as they were raised there. Past
        ``timeout_s``, or if the child dies, raises :class:`ReadAborted` (and the child is gone)."""
        if not self.running:
            self._start()
        try:
            self._conn.send((fn, args, kwargs))
            ready = self._conn.poll(self.timeout_s)
        except BaseException:  # Ctrl-C while waiting: the child may be stuck, so stop it
            self.stop()
            raise
        if not ready:
            self.stop()
            raise ReadAborted(
                f"reading did not finish within {self.timeout_s:g} s (a corrupt file can make "
                "libhdf5 loop); the reader was stopped"
            )
        try:
            reply = self._conn.recv()
        except (EOFError, OSError):
            code = self.stop()
            how = f"signal {-code}" if code is not None and code < 0 else f"exit status {code}"
            raise ReadAborted(f"the reader process died ({how}) while reading (a corrupt file?)") from None
        if reply[0] == "ok":
            return reply[1]
        _, err, text = reply
        if err is None:
            raise RuntimeError(f"guarded call {getattr(fn, '__name__', fn)} failed in the reader process:\n{text}")
        raise err

    def stop(self) -> Optional[int]:
        """Kill the child (if any); returns its exit code."""
        process, self._process = self._process, None
        if process is None:
            return None
        if process.is_alive():
            process.kill()
        process.join(5)
        if self._conn is not None:
            self._conn.close()
            self._conn = None
        return process.exitcode

    def close(self) -> None:
        """Ask the child to finish, then make sure it has."""
        if self._process is not None and self._process.is_alive():
            try:
                self._conn.send(None)
                self._process.join(2)
            except (OSError, BrokenPipeError):
                pass
        self.stop()

    def __enter__(self) -> "GuardedWorker":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
