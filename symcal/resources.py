"""Resource guard: a time and memory budget, progress, and a prompt Ctrl-C.

The exact derivations call :func:`checkpoint` between their (short) steps.
Under :func:`guard` a checkpoint raises :class:`~symcal.errors.BudgetError`
once the wall time or the resident set size exceeds the budget, and
:func:`stage` forwards progress messages (at most one per second) to the
caller's callback.

A call into python-flint cannot be interrupted from Python: a signal handler,
and so ``KeyboardInterrupt``, only runs when the call returns, and python-flint
keeps the GIL, so no other thread of the process runs meanwhile either.  The
command line therefore runs each command in a forked child process
(:func:`run_isolated`): the parent only waits, so it acts on Ctrl-C at once
(it kills the child and exits with code 130) and enforces the budget with a
hard stop (the child is killed 0.5 s after its deadline if it has not stopped
by itself at a checkpoint, or as soon as its resident set exceeds the memory
budget; exit code 2, one line on stderr).  :func:`guard` alone (for API users)
also starts a watchdog thread that interrupts long *Python* loops without
checkpoints.

Under an address-space limit (``ulimit -v``, ``RLIMIT_AS``) a failed allocation
inside python-flint (or GMP) is not an exception: the library prints its own
message and aborts the process.  The parent therefore also stops the child, with
one line and exit code 2, when its mapped address space comes within
:data:`AS_HEADROOM` of that limit, before an allocation fails; a child that
aborted all the same (one allocation larger than the headroom) is reported in
one line naming the limit, with exit code 2.

>>> with guard(seconds=60, memory_bytes=None):
...     checkpoint()
"""

from __future__ import annotations

import os
import signal
import socket
import sys
import threading
import time
from contextlib import contextmanager

from symcal.errors import BudgetError

GRACE = 0.5  # seconds the main thread gets to stop by itself
POLL = 0.1  # watchdog polling interval
#: Share of an address-space limit (``ulimit -v``) kept free: the isolated child is stopped
#: when its mapped address space exceeds ``(1 - AS_HEADROOM)`` times the limit.
AS_HEADROOM = 0.1

_state = {"deadline": None, "memory": None, "seconds": None, "progress": None, "last": 0.0, "t0": 0.0,
          "exceeded": None}


def rss_bytes() -> int:
    """Resident set size of this process (Linux ``/proc``; 0 where unavailable)."""
    try:
        with open("/proc/self/statm", "rb") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return 0


def address_space_limit() -> int | None:
    """The soft address-space limit of this process (``ulimit -v``, ``RLIMIT_AS``) in bytes;
    None when there is none (or it cannot be read)."""
    try:
        import resource

        soft = resource.getrlimit(resource.RLIMIT_AS)[0]
    except (ImportError, OSError, ValueError, AttributeError):
        return None
    return None if soft == resource.RLIM_INFINITY or soft <= 0 else int(soft)


def _address_space_message(limit: int, mapped: int | None = None) -> str:
    """One line about the address-space limit: nearly reached (``mapped``), or an abort under it."""
    if mapped is not None:
        return (f"address-space limit of {_size(limit)} (ulimit -v) nearly reached ({_size(mapped)} mapped); the run "
                f"was stopped before an allocation failed (raise the limit, or run a smaller problem)")
    return (f"the computation was aborted by a failed allocation inside a C library (python-flint/GMP; the line "
            f"before is its own message) under the address-space limit of {_size(limit)} (ulimit -v); raise the limit")


def memory_error_message() -> str:
    """One line for a ``MemoryError`` (a failed allocation in Python or numpy), naming the limit if any."""
    limit = address_space_limit()
    return "out of memory: an allocation failed" + (
        f" under the address-space limit of {_size(limit)} (ulimit -v); raise the limit" if limit is not None
        else "; free memory or run a smaller problem")


def peak_rss_bytes() -> int:
    """Peak resident set size of this process so far."""
    import resource

    kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return kb * 1024 if sys.platform != "darwin" else kb


def _size(n: int) -> str:
    if n >= 2**30:
        return f"{n / 2**30:.3g} GB"
    return f"{n / 2**20:.0f} MB" if n >= 2**20 else f"{n / 2**10:.3g} kB"  # not "0 MB" for --budget-memory 1K


def _budget_message() -> str | None:
    st = _state
    if st["deadline"] is not None and time.monotonic() > st["deadline"]:
        return f"time budget of {st['seconds']:g} s exceeded; the run was stopped (raise it with --budget-seconds)"
    if st["memory"] is not None:
        rss = rss_bytes()
        if rss > st["memory"]:
            return (f"memory budget of {_size(st['memory'])} exceeded ({_size(rss)} resident); "
                    f"the run was stopped (raise it with --budget-memory)")
    return None


def checkpoint() -> None:
    """Raise :class:`BudgetError` if the active budget is exceeded (cheap; a no-op
    outside :func:`guard`)."""
    st = _state
    if st["deadline"] is None and st["memory"] is None:
        return
    msg = st["exceeded"] or _budget_message()
    if msg:
        st["exceeded"] = msg
        raise BudgetError(msg)


def stage(message: str) -> None:
    """Report progress of a long step (forwarded at most once per second)."""
    st = _state
    cb = st["progress"]
    checkpoint()
    if cb is None:
        return
    now = time.monotonic()
    if now - st["last"] >= 1.0:
        st["last"] = now
        cb(message)


class _Watchdog(threading.Thread):
    """Watches SIGINT (wakeup fd) and the budget while the main thread computes."""

    def __init__(self, rfd: socket.socket):
        super().__init__(name="symcal-watchdog", daemon=True)
        self.rfd = rfd
        self.stop = threading.Event()
        self.handled = threading.Event()  # the main thread ran its SIGINT handler
        self.budget_interrupt = False  # the watchdog interrupted the main thread for the budget

    def run(self):
        import _thread

        pending = None  # (exit code, message, since)
        while not self.stop.is_set():
            sigint = False
            try:
                data = self.rfd.recv(64)
                sigint = any(b == signal.SIGINT for b in data)
            except (BlockingIOError, socket.timeout):
                pass
            except OSError:
                return
            if self.stop.is_set():
                return
            now = time.monotonic()
            if pending is None:
                if sigint:
                    pending = (130, "symcal: interrupted", now)
                else:
                    msg = _budget_message()
                    if msg:
                        _state["exceeded"] = msg
                        self.budget_interrupt = True
                        pending = (2, f"symcal: error: {msg}", now)
                        _thread.interrupt_main()  # the guard turns this KeyboardInterrupt into BudgetError
                continue
            # the main thread unwinds once it has run its handler; give it longer then
            limit = 5.0 if self.handled.is_set() else GRACE
            if now - pending[2] > limit and not self.stop.is_set():
                # the main thread is inside a long C call: end the process ourselves
                try:
                    sys.stderr.write(pending[1] + "\n")
                    sys.stderr.flush()
                finally:
                    os._exit(pending[0])


@contextmanager
def guard(seconds: float | None = None, memory_bytes: int | None = None, progress=None, watchdog: bool = True):
    """Run a block under a time and memory budget.

    Parameters
    ----------
    seconds : float, optional
        Wall-time budget from entry.
    memory_bytes : int, optional
        Resident-set-size budget.
    progress : callable, optional
        Receives the messages of :func:`stage`.
    watchdog : bool
        Start the watchdog thread (main thread only): Ctrl-C and the budget act
        within about a second even inside a long C call.

    Raises
    ------
    BudgetError
        When the budget is exceeded at a checkpoint (or the watchdog interrupted
        the main thread for it).
    """
    st = _state
    saved = dict(st)
    now = time.monotonic()
    st.update(deadline=None if seconds is None else now + seconds, seconds=seconds, memory=memory_bytes,
              progress=progress, last=-1.0, t0=now, exceeded=None)
    dog = None
    old_fd = old_handler = None
    sock_pair = None
    if watchdog and threading.current_thread() is threading.main_thread():
        try:
            r, w = socket.socketpair()
            r.settimeout(POLL)
            w.setblocking(False)
            old_fd = signal.set_wakeup_fd(w.fileno(), warn_on_full_buffer=False)
            sock_pair = (r, w)
            dog = _Watchdog(r)

            def _on_sigint(signum, frame):
                dog.handled.set()
                raise KeyboardInterrupt

            old_handler = signal.signal(signal.SIGINT, _on_sigint)
            dog.start()
        except (ValueError, OSError):  # not the main thread of the main interpreter
            dog = None
    try:
        yield
    except KeyboardInterrupt:
        if dog is not None and dog.budget_interrupt and st["exceeded"]:
            raise BudgetError(st["exceeded"]) from None
        raise
    finally:
        if dog is not None:
            dog.stop.set()
            signal.signal(signal.SIGINT, old_handler)
            signal.set_wakeup_fd(old_fd if old_fd is not None else -1)
            dog.join(timeout=1.0)
            for s in sock_pair:
                s.close()
        st.clear()
        st.update(saved)


# ---------------------------------------------------------------------------------------
# Process isolation for the command line
# ---------------------------------------------------------------------------------------

def can_isolate() -> bool:
    """Is :func:`run_isolated` available (a POSIX ``fork`` and Linux ``/proc``)?"""
    return hasattr(os, "fork") and os.path.exists("/proc/self/statm")


def _rss_of(pid: int, field: int = 1) -> int:
    """Resident set (``field`` 1) or mapped address space (``field`` 0) of process ``pid``, bytes."""
    try:
        with open(f"/proc/{pid}/statm", "rb") as fh:
            return int(fh.read().split()[field]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return 0


def _die_with_parent() -> None:
    """Ask Linux to kill this (child) process when its parent dies."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def run_isolated(fn, seconds: float | None = None, memory_bytes: int | None = None, poll: float = 0.05) -> int:
    """Run ``fn()`` (which returns an exit code) in a forked child and wait.

    The parent handles Ctrl-C (the child ignores SIGINT): it kills the child
    and returns 130 after printing ``symcal: interrupted``.  It kills the child
    and returns 2 with a one-line message when the child runs ``GRACE`` seconds
    past ``seconds`` (the child's own :func:`checkpoint` normally stops it first,
    with the same message) or its resident set exceeds ``memory_bytes``.  The
    child's exit code is returned otherwise (``128 + signal`` if it was killed).
    Latency: about ``poll`` seconds, whatever the child is doing.  Under an address-space
    limit (:func:`address_space_limit`) the child is also stopped (exit code 2, one line) when
    its mapped address space exceeds ``1 - AS_HEADROOM`` of the limit, and a child that aborts
    (SIGABRT: python-flint's and GMP's answer to a failed allocation) is named in one line,
    exit code 2."""
    sys.stdout.flush()
    sys.stderr.flush()
    t0 = time.monotonic()
    as_limit = address_space_limit()
    pid = os.fork()
    if pid == 0:  # child
        code = 1
        try:
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            _die_with_parent()
            code = fn()
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
        except BaseException:  # noqa: BLE001 - report and exit like an uncaught exception
            import traceback

            traceback.print_exc()
            code = 1
        finally:
            try:
                sys.stdout.flush()
                sys.stderr.flush()
            finally:
                os._exit(code if isinstance(code, int) else 1)
    deadline = None if seconds is None else t0 + seconds + GRACE
    msg = None
    try:
        while True:
            done, status = os.waitpid(pid, os.WNOHANG)
            if done:
                code = os.waitstatus_to_exitcode(status)
                if code == -signal.SIGABRT and as_limit is not None:
                    sys.stderr.write(f"symcal: error: {_address_space_message(as_limit)}\n")
                    sys.stderr.flush()
                    return 2
                return 128 - code if code < 0 else code
            now = time.monotonic()
            if deadline is not None and now > deadline:
                msg = f"time budget of {seconds:g} s exceeded; the run was stopped (raise it with --budget-seconds)"
            elif memory_bytes is not None and (rss := _rss_of(pid)) > memory_bytes:
                msg = (f"memory budget of {_size(memory_bytes)} exceeded ({_size(rss)} resident); "
                       f"the run was stopped (raise it with --budget-memory)")
            elif as_limit is not None and (mapped := _rss_of(pid, 0)) > (1 - AS_HEADROOM) * as_limit:
                msg = _address_space_message(as_limit, mapped)
            if msg:
                break
            time.sleep(poll)
    except KeyboardInterrupt:
        _kill(pid)
        sys.stderr.write("symcal: interrupted\n")
        sys.stderr.flush()
        return 130
    _kill(pid)
    sys.stderr.write(f"symcal: error: {msg}\n")
    sys.stderr.flush()
    return 2


def _kill(pid: int) -> None:
    try:
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
    except (ProcessLookupError, ChildProcessError):
        pass
