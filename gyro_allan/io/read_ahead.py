"""Read a recording in a forked child, into shared memory, while this process imports the analysis.

A fresh ``gyro-allan analyze BAG`` has two pieces of work before its first Allan pass: the
bag's read (decode loops that hold the GIL) and the analysis' imports (scipy and the fit's
modules: 0.5 s, which hold the GIL too; 0.8 s while numba and its cached kernels were among them). On a thread beside each other they
take their sum; here the read runs in a forked child on the other core. The child's sample
arrays are memfd maps (``shared_buffer``), so its result reaches the parent without copying them:
their file descriptors go over a Unix socket (SCM_RIGHTS), the rest of the series is
pickled beside them, and an error is raised here as the child raised it.

Only for a fresh, single-threaded process on Linux (``worth_forking``): forking a process
with other threads (a ROS node's executor, a Dask worker) may copy a lock another thread
holds, and once the analysis is imported there is nothing to overlap.
"""

from __future__ import annotations

import mmap
import os
import pickle
import signal
import socket
import sys
import threading
import traceback
from collections.abc import Callable
from dataclasses import fields, replace

import numpy as np

from gyro_allan.errors import InputError

#: every memfd map the child made: id(mmap) -> (mmap, fd); empty outside a reading child
_SHARED: dict[int, tuple[mmap.mmap, int]] = {}
_IN_CHILD = False
#: the most file descriptors one message carries (the series has three arrays)
_MAX_FDS = 16


def shared_buffer(nbytes: int) -> mmap.mmap:
    """A zero-filled anonymous map of nbytes for decoded samples: in a reading child a
    memfd's, which the parent maps after it (ForkedRead); elsewhere a private one."""
    if not _IN_CHILD:
        return mmap.mmap(-1, nbytes, flags=mmap.MAP_PRIVATE)
    fd = os.memfd_create("gyro_allan-samples", os.MFD_CLOEXEC)
    os.ftruncate(fd, nbytes)
    mm = mmap.mmap(fd, nbytes, flags=mmap.MAP_SHARED)
    _SHARED[id(mm)] = (mm, fd)
    return mm


def worth_forking() -> bool:
    """True in a single-threaded Linux process that has not imported the analysis yet."""
    return (sys.platform.startswith("linux") and hasattr(os, "memfd_create") and hasattr(socket, "send_fds")
            and threading.active_count() == 1 and "gyro_allan.core.fit" not in sys.modules)


def _export(a: np.ndarray) -> tuple[tuple, mmap.mmap]:
    """How to rebuild a non-empty array from the shared map it lies in, and that map; an
    array in private memory (a small one, a copy the timing check made) is copied into a
    new shared map first."""
    base = a
    while base is not None and not isinstance(base, mmap.mmap):
        base = getattr(base, "base", None)
    if base is None or id(base) not in _SHARED:
        base = shared_buffer(a.nbytes)
        column_major = a.ndim > 1 and a.strides[0] <= a.strides[-1]     # a bag's (n, 3) channels
        copy = np.ndarray(a.shape, a.dtype, buffer=base, order="F" if column_major else "C")
        copy[...] = a
        a = copy
    start = np.frombuffer(base, np.uint8).ctypes.data
    return (a.shape, a.dtype.str, a.strides, a.ctypes.data - start), base


def _child(sock: socket.socket, read: Callable, args: tuple, kwargs: dict) -> None:
    """Run read(*args, **kwargs) and send its series, or the exception it raised."""
    global _IN_CHILD
    _IN_CHILD = True
    try:
        series = read(*args, **kwargs)
        arrays, maps = {}, []
        for f in fields(series):
            value = getattr(series, f.name)
            if isinstance(value, np.ndarray) and value.size:
                spec, mm = _export(value)
                if all(m is not mm for m in maps):
                    maps.append(mm)
                arrays[f.name] = spec + (next(i for i, m in enumerate(maps) if m is mm),)
        rest = replace(series, **{name: getattr(series, name)[:0] for name in arrays})
        message = pickle.dumps(("ok", rest, arrays), protocol=pickle.HIGHEST_PROTOCOL)
        fds = [_SHARED[id(mm)][1] for mm in maps]
    except BaseException as exc:  # noqa: BLE001 - everything goes to the parent, which raises it
        try:
            message = pickle.dumps(("raised", exc, traceback.format_exc()), protocol=pickle.HIGHEST_PROTOCOL)
        except Exception:  # noqa: BLE001 - an exception that does not pickle
            message = pickle.dumps(("raised", None, traceback.format_exc()), protocol=pickle.HIGHEST_PROTOCOL)
        fds = []
    sock.sendall(len(message).to_bytes(8, "little"))
    socket.send_fds(sock, [message[:1]], fds)
    sock.sendall(message[1:])


def _end_with_parent(ppid: int) -> None:
    """Have the kernel kill this child when its parent ends (prctl PR_SET_PDEATHSIG): a
    parent stopped by SIGTERM or SIGKILL leaves no reader behind to finish a 13 GB bag."""
    import ctypes

    ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)          # PR_SET_PDEATHSIG = 1
    if os.getppid() != ppid:                                           # it ended before the prctl
        os._exit(1)


def _recv_exact(sock: socket.socket, n: int) -> bytes:
    chunks, got = [], 0
    while got < n:
        chunk = sock.recv(min(n - got, 1 << 20))
        if not chunk:
            raise EOFError
        chunks.append(chunk)
        got += len(chunk)
    return b"".join(chunks)


class ForkedRead:
    """read(*args, **kwargs) started in a forked child; ``result()`` waits for its series.

    The child's stdout and stderr are this process', so a progress line it draws is seen."""

    def __init__(self, read: Callable, *args, **kwargs) -> None:
        parent, child = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
        sys.stdout.flush()
        sys.stderr.flush()
        ppid = os.getpid()
        self._pid = os.fork()
        if self._pid == 0:                                    # the child
            parent.close()
            code = 0
            try:
                _end_with_parent(ppid)
                _child(child, read, args, kwargs)
            except BaseException:  # noqa: BLE001 - the parent reports an empty answer
                code = 1
            finally:
                sys.stdout.flush()
                sys.stderr.flush()
                os._exit(code)
        child.close()
        self._sock = parent

    def result(self):
        """The child's series (its arrays on the child's shared maps), or what it raised."""
        fds: list[int] = []
        try:
            try:
                size = int.from_bytes(_recv_exact(self._sock, 8), "little")
                first, fds, _, _ = socket.recv_fds(self._sock, 1, _MAX_FDS)
                if not first:
                    raise EOFError
                message = first + _recv_exact(self._sock, size - 1)
            except EOFError:
                status = self._reap()
                why = (f"signal {os.WTERMSIG(status)}" if os.WIFSIGNALED(status)
                       else f"exit status {os.WEXITSTATUS(status)}")
                raise InputError(f"the process reading the recording ended without a result ({why}; signal 9 is "
                                 f"usually the kernel's out-of-memory killer) — free memory or read a shorter "
                                 f"recording") from None
            try:
                kind, payload, extra = pickle.loads(message)
                self._reap()                                   # it ends once it has sent
                if kind == "raised":
                    if payload is None:
                        raise RuntimeError(f"the process reading the recording failed:\n{extra}")
                    if not isinstance(payload, Exception):
                        raise payload                          # KeyboardInterrupt, SystemExit
                    payload.add_note(f"in the process reading the recording:\n{extra}")
                    raise payload
                maps = [mmap.mmap(fd, os.fstat(fd).st_size, flags=mmap.MAP_SHARED) for fd in fds]
                arrays = {name: np.ndarray(shape, np.dtype(dtype), buffer=maps[i], offset=offset, strides=strides)
                          for name, (shape, dtype, strides, offset, i) in extra.items()}
                return replace(payload, **arrays)
            finally:
                for fd in fds:
                    os.close(fd)
        finally:
            self.close()

    def _reap(self) -> int:
        """Wait for the child to end; its wait status."""
        _, status = os.waitpid(self._pid, 0)
        self._pid = 0
        return status

    def close(self) -> None:
        """Stop a child still reading and reap it (result() does this itself)."""
        if self._pid:
            try:
                os.kill(self._pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            self._reap()
        self._sock.close()
