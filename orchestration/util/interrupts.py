"""Ctrl-C without crashing the host: a KeyboardInterrupt is never raised inside an FMU.

The FMUs run their Python code in this process, called from pythonfmu's native layer.  Python
raises KeyboardInterrupt in whatever Python code runs when SIGINT arrives; raised inside an FMU
callback, before the callback's guard is entered (at the wrapper's first instruction), it leaves
pythonfmu 0.7.0's native layer with an exception that it handles by releasing the instance's
references once too often: the host then dies with a segmentation fault instead of stopping
(docs/pythonfmu-workarounds.md).  :func:`install` replaces the SIGINT handler with one that
raises only outside FMU code; inside, it tries again 5 ms later (SIGALRM), until the master's
own code runs.

:func:`ending` is the other end: once the command's outcome is decided, a Ctrl-C changes nothing.
"""
from __future__ import annotations

import os
import re
import signal
import sys
import threading

__all__ = ["install", "in_fmu_code", "quiet_interrupt_at_start", "raised", "ending",
           "is_command"]

#: the module names under which the FMUs pack their sources (orchestration.components.build.package_name)
_FMU_MODULE = re.compile(r"pza_\w+_[0-9a-f]{16}(\.|$)|fmu_\w+_[0-9a-f]{16}$")
_RETRY = 0.005
_RAISED = [0]


def raised() -> int:
    """How many KeyboardInterrupts :func:`_handler` has raised in this process.  A run that
    failed while the count grew failed because of Ctrl-C (a KeyboardInterrupt that landed in
    code an FMU's native layer called, e.g. while it imports the FMU's module at instantiation,
    comes back as that FMU's error): the caller reports an interruption, not a failed run."""
    return _RAISED[0]


def in_fmu_code(frame) -> bool:
    """Whether ``frame`` or one of its callers is code of an FMU (a pythonfmu callback)."""
    while frame is not None:
        if _FMU_MODULE.match(frame.f_globals.get("__name__") or ""):
            return True
        frame = frame.f_back
    return False


def _handler(signum, frame):
    if in_fmu_code(frame):
        signal.setitimer(signal.ITIMER_REAL, _RETRY)
        return
    _RAISED[0] += 1
    raise KeyboardInterrupt


def install() -> None:
    """Route SIGINT through :func:`_handler` in this process (main thread only; idempotent)."""
    if threading.current_thread() is not threading.main_thread():
        return
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        signal.signal(signal.SIGINT, _handler)
        signal.signal(signal.SIGALRM, _handler)


def _race_note(unraisable) -> bool:
    """Whether an unraisable exception is CPython's note of a signal that was delivered just
    before its handler became ``SIG_IGN`` (``OSError: Signal 2 ignored due to race condition``,
    bpo-43406), which :func:`ending` makes no line of."""
    exc = unraisable.exc_value
    return isinstance(exc, OSError) and "ignored due to race condition" in str(exc)


def ending() -> None:
    """The command's outcome is decided (its output flushed, its one line, if any, about to be
    printed): from here to the end of the process a Ctrl-C changes nothing, and the command ends
    with its own status and line (docs/reliability.md, "One error path").

    What is left is the interpreter's end (threads joined, atexit, module teardown: ~0.15 s
    after `pza-cosim list` under load); Python gives SIGINT back its default action in that
    teardown, so a Ctrl-C there ended the process by SIGINT with no line, and one in an atexit
    callback printed a traceback.  SIGINT is ignored instead (``SIG_IGN`` survives the
    teardown), and the retry timer of :func:`_handler` cancelled: the Ctrl-C it would retry
    came too late to interrupt anything.  A signal pending when this is called is handled by
    the handler in place first (``signal.signal`` does that), so it may still raise
    KeyboardInterrupt here: the caller reports that as an interruption.  Main thread only;
    idempotent."""
    if threading.current_thread() is not threading.main_thread():
        return
    if not getattr(sys.unraisablehook, "_pza_ending", False):
        previous = sys.unraisablehook

        def hook(unraisable):
            if not _race_note(unraisable):
                previous(unraisable)
        hook._pza_ending = True  # type: ignore[attr-defined]
        sys.unraisablehook = hook
    signal.setitimer(signal.ITIMER_REAL, 0)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGALRM, signal.SIG_IGN)


def is_command() -> bool:
    """Whether this process is the ``pza-cosim`` command (the console script, or
    ``python -m orchestration.cli``; ``-m`` while the package is being found)."""
    argv0 = sys.argv[0] if sys.argv else ""
    return os.path.basename(argv0) in ("pza-cosim", "-m") or \
        argv0.replace(os.sep, "/").endswith("orchestration/cli.py")


def _quiet_hook(previous):
    def hook(tp, value, tb):
        # raised(): a KeyboardInterrupt that an extension's import turned into its own error
        # (numpy: "Importing the numpy C-extensions failed ... PyCapsule_Import could not
        # import module 'datetime'", 30 lines, the interrupt not chained)
        interrupted = issubclass(tp, KeyboardInterrupt) or raised() > 0
        if interrupted and is_command() and "--debug" not in sys.argv:
            # Ctrl-C while the command starts (importing numpy, fmpy, matplotlib: ~1 s), before
            # main() has its own handler: one line, no traceback; Python then ends the process
            # by SIGINT as for any unhandled interrupt (status 130 in a shell)
            sys.stderr.write("pza-cosim: interrupted while starting; nothing was run\n")
            if not issubclass(tp, KeyboardInterrupt):  # the same end as a KeyboardInterrupt's
                sys.stderr.flush()
                signal.signal(signal.SIGINT, signal.SIG_DFL)
                os.kill(os.getpid(), signal.SIGINT)
            return
        previous(tp, value, tb)
    hook._pza_quiet = True  # type: ignore[attr-defined]
    return hook


def quiet_interrupt_at_start() -> None:
    """Make a Ctrl-C that comes before the command's own handler one line, not a traceback.

    Only for the ``pza-cosim`` process (decided when the interrupt is reported, so importing
    the package elsewhere, in a notebook or a test, changes nothing); idempotent."""
    if not getattr(sys.excepthook, "_pza_quiet", False):
        sys.excepthook = _quiet_hook(sys.excepthook)
    if is_command():
        install()  # from here, a Ctrl-C is counted (raised()), whatever code it lands in
