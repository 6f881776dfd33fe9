"""Command line: parse, dispatch to the command's module, and the error and exit-code policy.

Every :class:`~symcal.errors.SymcalError` becomes one line on stderr and exit
code 2 (``--debug`` shows the traceback).  Output a closed pipe no longer reads
(``symcal ... | head``) ends the run quietly (exit 141, as coreutils); a
terminal or pipe that cannot encode Unicode gets ASCII.  Files are written
atomically (a temporary file in the same directory, then a rename), never over
an input.

The parser is :mod:`symcal.cli.parser`; each command is one module (:mod:`~symcal.cli.analyze`,
:mod:`~symcal.cli.table`, :mod:`~symcal.cli.emit`, :mod:`~symcal.cli.calibrate`,
:mod:`~symcal.cli.simulate`, :mod:`~symcal.cli.listing`) whose ``run(args, say)`` :data:`COMMANDS`
names; progress, printing and output files are :mod:`symcal.cli.common`.
"""

from __future__ import annotations

import gc
import os
import sys

import symcal.resources as resources
from symcal.cli import analyze, calibrate, emit, listing, simulate, table
from symcal.cli.common import (DEFAULT_BUDGET_SECONDS, Heartbeat, Progress, can_encode, print_text, progress_after,
                               progress_mode, quiet_exit_on_broken_pipe, say_error)
from symcal.cli.parser import build_parser
from symcal.errors import SymcalError, escape_text

#: The thread-count variables of the BLAS libraries numpy and scipy load (OpenBLAS, its
#: OpenMP build, MKL, BLIS).  See :func:`limit_blas_threads`.
BLAS_THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "GOTO_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS",
                         "BLIS_NUM_THREADS")

#: The dispatch table: command -> ``run(args, say)`` of its module.
COMMANDS = {"analyze": analyze.run, "table": table.run, "emit": emit.run, "calibrate": calibrate.run,
            "simulate": simulate.run, "list": listing.run}


def limit_blas_threads(environ=None, modules=None) -> bool:
    """Single-threaded BLAS for the command line, unless the user chose otherwise.

    symcal's numeric work is many small matrices (closure Jacobians of 18–36 rows,
    identification matrices of a few hundred): a threaded BLAS splits each SVD or
    solve over the cores and its threads spin between calls.  With the default
    numpy wheel (threaded OpenBLAS) one ``symcal analyze 6-UPS`` spent about 5 s of
    CPU in small SVDs instead of 0.24 s on a 2-core machine.  The numbers do not
    depend on the thread count (the golden reports are byte-identical with 1 and 2
    threads; README, Performance).

    Sets every variable of :data:`BLAS_THREAD_VARIABLES` to ``"1"`` when none of them
    is set (a value the user set is never overridden: then none is touched) and numpy
    is not imported yet (a BLAS reads them when it is loaded; once it is loaded they
    would only reach child processes, so nothing is set).  Called by :func:`main` run
    as the program only: ``import symcal`` leaves the BLAS to the caller.  Returns
    whether it set them.

    ``environ`` (default ``os.environ``) and ``modules`` (default ``sys.modules``)
    are for tests.
    """
    environ = os.environ if environ is None else environ
    modules = sys.modules if modules is None else modules
    if "numpy" in modules or any(environ.get(v) for v in BLAS_THREAD_VARIABLES):
        return False
    for v in BLAS_THREAD_VARIABLES:
        environ[v] = "1"
    return True



def main(argv=None) -> int:
    if argv is None:  # run as the program (not main([...]) from Python): before numpy is imported
        limit_blas_threads()
        gc.freeze()  # the imported modules' objects are never garbage: collections skip them
    for stream in (sys.stdout, sys.stderr):  # never fail on a character the stream cannot encode
        try:
            if not can_encode(stream, "⊥§δ"):
                stream.reconfigure(errors="backslashreplace")
        except (AttributeError, ValueError):
            pass
    ap = build_parser()
    try:
        args = ap.parse_args(argv)
    except BrokenPipeError:
        return quiet_exit_on_broken_pipe()
    try:
        if args.version:
            from symcal.version import symcal_version

            print_text(symcal_version())
            return 0
        if not args.command:
            ap.print_help()
            return 2
    except BrokenPipeError:
        return quiet_exit_on_broken_pipe()
    say = Progress(progress_mode(args), after=progress_after())
    seconds = args.budget_seconds
    if seconds is None:
        seconds = DEFAULT_BUDGET_SECONDS.get(args.command, 60.0)
    seconds = seconds or None  # 0: no limit
    # Run as the program (argv None): the command runs in a child process that the
    # parent can stop at once (Ctrl-C, budget), even inside a long C call.
    isolated = argv is None and resources.can_isolate()
    if isolated:
        return resources.run_isolated(lambda: _run(args, say, seconds, isolated), seconds=seconds,
                                      memory_bytes=args.budget_memory)
    return _run(args, say, seconds, isolated)


def _run(args, say, seconds, isolated) -> int:
    """The command under its budget, with the exit-code policy: 0, 2 for a :class:`SymcalError`
    (one line), 130 interrupted, 141 a closed pipe, 1 a bug in symcal (one line; ``--debug``: the traceback)."""
    try:
        with resources.guard(seconds=seconds, memory_bytes=None if isolated else args.budget_memory,
                             progress=say, watchdog=not isolated), Heartbeat(say):
            COMMANDS[args.command](args, say)
        sys.stdout.flush()
    except BrokenPipeError:
        return quiet_exit_on_broken_pipe()
    except SymcalError as exc:
        if args.debug:
            raise
        say_error(escape_text(" ".join(str(exc).split())))
        return 2
    except KeyboardInterrupt:
        print("symcal: interrupted", file=sys.stderr)
        return 130
    except MemoryError:
        if args.debug:
            raise
        say_error(resources.memory_error_message())
        return 2
    except Exception as exc:  # a bug in symcal: still one line, the traceback with --debug
        if args.debug:
            raise
        print_text(f"symcal: internal error: {type(exc).__name__}: {escape_text(' '.join(str(exc).split()))} "
                   f"(rerun with --debug and report it)", sys.stderr)
        return 1
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
