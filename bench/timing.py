"""Timing helper shared by the benchmark scripts."""

from __future__ import annotations

import os
import platform
import statistics
import struct
import sys
import time

REPEATS = 7


def median_ms(fn) -> float:
    """Median wall time of ``fn()`` in milliseconds over ``REPEATS`` runs, after a warm-up."""
    fn()
    times = []
    for _ in range(REPEATS):
        t = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t) * 1000)
    return statistics.median(times)


class Instructions:
    """User-space instructions retired by every thread of this process between :meth:`start`
    and :meth:`stop`, from Linux perf events (``perf_event_open``, one counter per thread).

    Unlike seconds, the count does not move with the machine's load or clock: the same code
    on the same inputs retires the same instructions to ~0.1 % (the spin-waits of the
    threads are the noise), so two versions of the code compare across runs and sessions.
    It counts work, not stalls: a change that only waits less on memory shows in seconds
    alone. Threads and processes started after :meth:`start` count once they have ended (the
    search's helper processes, joined at its end); those still running at :meth:`stop` do
    not (``new_threads`` says how many threads there were): start the thread pools first.
    ``available`` is False where perf events cannot be opened (not Linux, or
    ``kernel.perf_event_paranoid`` > 2)."""

    _ATTR_SIZE = 112  # struct perf_event_attr, PERF_ATTR_SIZE_VER5

    def __init__(self) -> None:
        self._fds: dict[int, int] = {}
        self._base: dict[int, int] = {}
        self._attr = self._libc = None  # the event's description and libc, made once
        self.new_threads = 0
        probe = self._open(os.getpid())
        self.available = probe is not None
        if probe is not None:
            os.close(probe)

    def _open(self, tid: int) -> int | None:
        import ctypes

        # perf_event_open's syscall number on this machine, None where there is none
        nr = {"x86_64": 298, "aarch64": 241}.get(platform.machine())
        if not sys.platform.startswith("linux") or nr is None:
            return None
        if self._attr is None:
            self._libc = ctypes.CDLL(None, use_errno=True)
            self._attr = (ctypes.c_uint8 * self._ATTR_SIZE)()
            # type PERF_TYPE_HARDWARE (0), size, config PERF_COUNT_HW_INSTRUCTIONS (1)
            struct.pack_into("IIQ", self._attr, 0, 0, self._ATTR_SIZE, 1)
            # flags at offset 40: inherit (bit 1: the processes and threads a counted thread
            # starts from now on are counted with it, once they end), exclude_kernel (bit 5),
            # exclude_hv (bit 6)
            struct.pack_into("Q", self._attr, 40, (1 << 1) | (1 << 5) | (1 << 6))
        fd = self._libc.syscall(nr, self._attr, tid, -1, -1, 0)
        return fd if fd >= 0 else None

    @staticmethod
    def _threads() -> list[int]:
        return [int(t) for t in os.listdir("/proc/self/task")]

    def _read(self, fd: int) -> int:
        return struct.unpack("q", os.read(fd, 8))[0]

    def start(self) -> None:
        for fd in self._fds.values():
            os.close(fd)
        self._fds = {}
        for tid in self._threads():
            fd = self._open(tid)
            if fd is not None:
                self._fds[tid] = fd
        self._base = {tid: self._read(fd) for tid, fd in self._fds.items()}

    def stop(self) -> int:
        """Instructions since :meth:`start`, summed over the threads that existed then."""
        total = sum(self._read(fd) - self._base[tid] for tid, fd in self._fds.items())
        self.new_threads = len(set(self._threads()) - set(self._fds))
        return total
