"""What the commands share: progress on stderr, printing, output files, the target and the
budget defaults.

Progress goes to stderr: always on a terminal or with ``--progress``; when
stderr is not a terminal, only once the run has taken longer than
:data:`PROGRESS_AFTER` seconds (environment ``SYMCAL_PROGRESS_AFTER``);
never with ``--quiet``.  A terminal or pipe that cannot encode Unicode gets
ASCII.  Files are written atomically (a temporary file in the same directory,
then a rename), never over an input.
"""

from __future__ import annotations

import os
import stat
import sys
import tempfile
import threading
import time

from symcal.errors import SymcalError, escape_text

#: Seconds after which a run whose stderr is not a terminal starts to print progress.
PROGRESS_AFTER = 2.0
#: Seconds between "still working" lines while one stage runs long.
PROGRESS_EVERY = 10.0
#: Text for streams that cannot encode the report's symbols.
ASCII_FALLBACK = {"⊥": "perp", "§": "sec. ", "–": "-", "—": "-", "×": "x", "≡": "==", "≤": "<=", "≥": ">=",
                  "‖": "||", "·": "*", "δ": "d", "θ": "theta", "α": "alpha", "β": "beta", "σ": "sigma",
                  "ξ": "xi", "η": "eta", "λ": "lambda", "Λ": "Lambda", "Σ": "Sum", "∑": "Sum", "→": "->", "…": "..."}
# Default wall-time budget per command (seconds); --budget-seconds overrides, 0 disables.
DEFAULT_BUDGET_SECONDS = {"analyze": 60.0, "table": 60.0, "emit": 60.0, "simulate": 600.0, "calibrate": 600.0}


class Progress:
    """Stage messages on stderr, with a heartbeat for long stages.

    ``mode``: ``"always"`` (a terminal, or ``--progress``), ``"late"`` (not a
    terminal: silent for the first ``after`` seconds, then every stage, and the
    stage running at that moment) or ``"off"`` (``--quiet``).  While one stage
    runs longer than ``every`` seconds, :meth:`tick` repeats it with "still
    working"."""

    def __init__(self, mode: str, after: float = PROGRESS_AFTER, every: float = PROGRESS_EVERY,
                 clock=time.perf_counter, stream=None):
        self.mode, self.after, self.every, self.clock = mode, after, every, clock
        self.stream = stream
        self.t0 = clock()
        self.last = None
        self.printed_at = None
        self.lock = threading.Lock()

    @property
    def enabled(self) -> bool:
        return self.mode != "off"

    def _emit(self, msg: str, now: float):
        stream = self.stream or sys.stderr
        try:
            # the line and its newline in one write: sys.stderr is unbuffered (write_through, raw
            # FileIO), so print() would write them apart, and a run killed between the two (Ctrl-C:
            # the parent kills the child, then prints "symcal: interrupted") left half a line
            stream.write(f"[{now - self.t0:6.1f}s] {msg}\n")
            stream.flush()
        except (BrokenPipeError, ValueError, OSError):
            self.mode = "off"
        self.printed_at = now

    def __call__(self, msg: str):
        with self.lock:
            now = self.clock()
            self.last = msg
            if self.mode == "always" or (self.mode == "late" and now - self.t0 >= self.after):
                self._emit(msg, now)

    def tick(self):
        """Called about twice a second by the heartbeat thread."""
        with self.lock:
            if self.mode == "off" or self.last is None:
                return
            now = self.clock()
            if self.printed_at is None:
                if self.mode == "always" or now - self.t0 >= self.after:
                    self._emit(self.last, now)
            elif now - self.printed_at >= self.every:
                self._emit(f"{self.last} (still working)", now)


class Heartbeat:
    """A daemon thread calling ``progress.tick()`` until stopped."""

    def __init__(self, progress: Progress, period: float = 0.5):
        self.progress, self.period = progress, period
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, name="symcal-progress", daemon=True)

    def _run(self):
        while not self.stop.wait(self.period):
            self.progress.tick()

    def __enter__(self):
        if self.progress.enabled:
            self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        if self.thread.is_alive():
            self.thread.join(timeout=1.0)
        return False


def progress_mode(args) -> str:
    if getattr(args, "quiet", False):
        return "off"
    if getattr(args, "progress", False):
        return "always"
    try:
        return "always" if sys.stderr.isatty() else "late"
    except (AttributeError, ValueError):
        return "late"


def progress_after() -> float:
    try:
        v = float(os.environ.get("SYMCAL_PROGRESS_AFTER", PROGRESS_AFTER))
    except ValueError:
        return PROGRESS_AFTER
    return v if v >= 0 else PROGRESS_AFTER


# -- the target ------------------------------------------------------------------------------

def load_target(args, target_text=None):
    """The command's target (:func:`symcal.targets.load_target`): a URDF (``--tip``, ``--base``,
    tolerances), a serial TOML spec, a built-in or a spec; tolerance options only for URDF files."""
    from symcal import targets  # the URDF reader and the numeric instance: loaded when a command runs

    text = args.target if target_text is None else target_text
    return targets.load_target(text, tip=getattr(args, "tip", None), base=getattr(args, "base", None),
                               angle_tol=getattr(args, "angle_tol", None), length_tol=getattr(args, "length_tol", None))


def mechanism(target_text, target=None):
    """The mechanism ``target`` (default: the one ``target_text`` names); a limb is refused."""
    from symcal import targets

    target = targets.resolve(target_text) if target is None else target
    if targets.kind(target) == "limb":
        raise SymcalError(f"{escape_text(target_text)} is a limb; this command needs a mechanism (e.g. 3-RPS or a spec file)")
    return target


def check_noise_options(args):
    """``--noise-position`` and ``--noise-orientation``, refused by option name (:func:`symcal.calibration.checks.check_noise`)."""
    from symcal.calibration.checks import check_noise

    check_noise("--noise-position", args.noise_position)
    check_noise("--noise-orientation", args.noise_orientation)


# -- output ----------------------------------------------------------------------------------

def can_encode(stream, text: str) -> bool:
    enc = getattr(stream, "encoding", None) or "ascii"
    try:
        text.encode(enc)
    except (UnicodeEncodeError, LookupError):
        return False
    return True


def to_ascii(text: str) -> str:
    """``text`` for a stream that cannot encode it: symbols spelled in ASCII,
    anything else backslash-escaped."""
    for k, v in ASCII_FALLBACK.items():
        text = text.replace(k, v)
    return text.encode("ascii", "backslashreplace").decode("ascii")


def print_text(text: str, stream=None):
    stream = stream or sys.stdout
    if not can_encode(stream, text):
        text = to_ascii(text)
    print(text, file=stream, flush=True)


def say_error(msg: str):
    print_text(f"symcal: error: {msg}", sys.stderr)


def same_file(a: str, b: str) -> bool:
    try:
        if os.path.exists(a) and os.path.exists(b):
            return os.path.samefile(a, b)  # also hard links and symlinks
        return os.path.realpath(a) == os.path.realpath(b)
    except (OSError, ValueError):
        return False


def check_output(path: str, inputs) -> str:
    """Refuse an output path that is one of the inputs, a directory, or in a directory that
    does not exist or cannot be written (checked before the work, not after it); return
    the path to write (symbolic links resolved, so that the link is kept)."""
    shown = escape_text(path)
    if not path:
        raise SymcalError("the output path is empty")
    for t in inputs:
        if isinstance(t, str) and t and same_file(path, t):
            raise SymcalError(f"output {shown} is the input {escape_text(t)}; choose another output file")
    try:
        st = os.stat(path)
    except FileNotFoundError:
        st = None
    except (OSError, ValueError) as exc:
        raise SymcalError(f"cannot write {shown}: {getattr(exc, 'strerror', None) or exc}") from None
    if st is not None and stat.S_ISDIR(st.st_mode):
        raise SymcalError(f"cannot write {shown}: it is a directory")
    if st is None or stat.S_ISREG(st.st_mode):  # written as a temporary file in its directory, then renamed
        directory = os.path.dirname(os.path.realpath(path))
        if not os.path.isdir(directory):
            raise SymcalError(f"cannot write {shown}: the directory {escape_text(directory)} does not exist")
        if not os.access(directory, os.W_OK | os.X_OK):
            raise SymcalError(f"cannot write {shown}: the directory {escape_text(directory)} is not writable")
    return os.path.realpath(path) if st is not None and stat.S_ISREG(st.st_mode) else path


def write(path: str, text: str, shown_path: str | None = None):
    """Write ``text`` to ``path`` atomically: a temporary file in the same
    directory, then :func:`os.replace` (a reader never sees half a file; a
    failed run leaves the old file).  A FIFO or device is written directly."""
    shown = escape_text(shown_path if shown_path is not None else path)
    data = text.encode("utf-8")
    try:
        try:
            st = os.stat(path)
        except FileNotFoundError:
            st = None
        if st is not None and not stat.S_ISREG(st.st_mode):
            with open(path, "wb") as fh:
                fh.write(data)
        else:
            directory = os.path.dirname(os.path.abspath(path))
            fd, tmp = tempfile.mkstemp(prefix="." + os.path.basename(path) + ".", suffix=".tmp", dir=directory)
            try:
                with os.fdopen(fd, "wb") as fh:
                    fh.write(data)
                    fh.flush()
                    os.fsync(fh.fileno())
                if st is not None:
                    mode = stat.S_IMODE(st.st_mode)
                else:
                    umask = os.umask(0)
                    os.umask(umask)
                    mode = 0o666 & ~umask
                os.chmod(tmp, mode)
                os.replace(tmp, path)
            except BaseException:
                try:
                    os.unlink(tmp)
                except OSError:
                    pass
                raise
    except (OSError, ValueError) as exc:
        raise SymcalError(f"cannot write {shown}: {getattr(exc, 'strerror', None) or exc}") from None
    print_text(f"wrote {shown}", sys.stderr)


def quiet_exit_on_broken_pipe() -> int:
    """stdout's reader went away: send further output to /dev/null and exit
    quietly with 128 + SIGPIPE, as coreutils do."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):
        pass
    return 141
