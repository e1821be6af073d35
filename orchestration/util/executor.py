"""One executor for every parallel command: this process, local worker processes, a Dask scheduler.

``check``, ``sweep`` and ``reproduce`` hand it independent tasks (a module-level function and
its arguments) and take the results as they complete (:meth:`Executor.results`):

* ``workers=0``: in this process, one task after the other, in the order they were submitted
  (an FMU that ends the process ends the command with it; no timeout can be enforced);
* ``workers=N``: N local worker processes (capped by the cores, the tasks and
  :data:`~orchestration.util.limits.MAX_WORKERS`; :attr:`Executor.description` says to what).
  A worker that dies (an exit, a signal) or runs past its task's timeout (it is killed) costs
  that task only: its result is a :class:`TaskLost` naming the cause ("the process ended with
  signal 11 (SIGSEGV) while running system X"), and a new worker takes the tasks after it.
  The workers die with their parent: on Linux ``prctl(PR_SET_PDEATHSIG, SIGKILL)`` is set in
  each worker (and the parent checked to be still the one that started it, since the parent
  may have died before), elsewhere a watcher thread ends a worker whose parent changed; an
  interrupt (Ctrl-C) or any other exception in the parent stops every worker within about a
  second (SIGINT, then SIGKILL) without waiting for the tasks in progress;
* ``scheduler="tcp://host:port"``: the workers of an existing Dask scheduler.  The address is
  probed first with a connect timeout (:data:`DEFAULT_CONNECT_TIMEOUT`, or the environment
  variable :data:`CONNECT_TIMEOUT_ENV`): a port that accepts and never answers, or answers
  something that is not Dask's handshake (an HTTP server), is a :class:`SchedulerError`
  naming the address, not a hang or distributed's "out of memory (3.07 EiB)".  ``dask`` and
  ``distributed`` are optional and imported only here.

Why not :class:`concurrent.futures.ProcessPoolExecutor`: one worker that dies breaks the whole
pool (``BrokenProcessPool`` for every pending task, so the other systems of a check are lost),
it has no per-task timeout and no way to kill one worker, and its ``shutdown`` waits for the
tasks in progress (two Ctrl-C left ``check`` running past 90 s).  ``multiprocessing.Pool``
waits forever for a task whose worker died.  The pool here is small: a pipe per worker and
``multiprocessing.connection.wait`` over the pipes and the process sentinels.
"""
from __future__ import annotations

import ctypes
import importlib
import multiprocessing
import multiprocessing.connection
import os
import pickle
import shutil
import signal
import socket
import struct
import sys
import tempfile
import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Any, Callable, Deque, Dict, Iterator, List, Optional, Tuple

from orchestration.util import threads
from orchestration.util.limits import MAX_WORKERS, cap_workers

__all__ = ["Executor", "Done", "TaskLost", "SchedulerError", "DEFAULT_CONNECT_TIMEOUT",
           "CONNECT_TIMEOUT_ENV", "connect_timeout_s", "process_end"]

#: seconds to connect to a Dask scheduler and get its handshake
DEFAULT_CONNECT_TIMEOUT = 10.0
#: the environment variable that overrides :data:`DEFAULT_CONNECT_TIMEOUT` [s]
CONNECT_TIMEOUT_ENV = "PZA_COSIM_CONNECT_TIMEOUT"
#: seconds the workers get to end on SIGINT (their temporary files removed) before SIGKILL
_GRACE = 1.0
#: the largest first frame of a Dask handshake we accept as one [bytes] (a real one: ~60)
_MAX_HANDSHAKE = 1 << 20


class TaskLost(RuntimeError):
    """A task that gave no result: its worker process ended, or it ran past its timeout."""


class SchedulerError(ConnectionError):
    """A Dask scheduler that cannot be used: unreachable, silent, or not Dask at all."""


@dataclass
class Done:
    """One finished task: its submit number, label, and the value or the error."""

    task: int
    label: str
    value: Any = None
    error: Optional[BaseException] = None


def connect_timeout_s(value: Optional[float] = None) -> float:
    """The connect timeout [s]: ``value``, else :data:`CONNECT_TIMEOUT_ENV`, else
    :data:`DEFAULT_CONNECT_TIMEOUT`; a value that is not a positive number is a ValueError
    naming it."""
    where = "the connect timeout"
    if value is None:
        text = os.environ.get(CONNECT_TIMEOUT_ENV)
        if text is None:
            return DEFAULT_CONNECT_TIMEOUT
        where = f"{CONNECT_TIMEOUT_ENV}={text!r}"
        try:
            value = float(text)
        except ValueError:
            raise ValueError(f"{where}: not a number of seconds") from None
    if not (isinstance(value, (int, float)) and 0 < value < float("inf")):
        raise ValueError(f"{where} = {value!r} s must be a positive finite number")
    return float(value)


def process_end(exitcode: Optional[int]) -> str:
    """``"the process ended with signal 11 (SIGSEGV)"`` / ``"... with exit code 0"``."""
    if exitcode is None:
        return "the process ended"
    if exitcode < 0:
        try:
            name = signal.Signals(-exitcode).name
        except ValueError:
            name = "unknown"
        return f"the process ended with signal {-exitcode} ({name})"
    return f"the process ended with exit code {exitcode}"


# ====================================================================== worker side
def _die_with_parent(parent_pid: int) -> None:
    """End this worker when ``parent_pid`` ends (see the module doc)."""
    armed = False
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            armed = libc.prctl(1, int(signal.SIGKILL), 0, 0, 0) == 0  # PR_SET_PDEATHSIG = 1
        except (OSError, AttributeError):
            armed = False
    if os.getppid() != parent_pid:  # the parent died before the signal was armed
        os._exit(1)
    if not armed:
        def watch() -> None:
            while os.getppid() == parent_pid:
                time.sleep(0.5)
            os._exit(1)

        threading.Thread(target=watch, name="pza-parent-watch", daemon=True).start()


def _picklable(exc: BaseException) -> BaseException:
    try:
        pickle.loads(pickle.dumps(exc))
        return exc
    except Exception:  # noqa: BLE001 - an exception with arguments pickle cannot rebuild
        return RuntimeError(f"{type(exc).__name__}: {exc}")


def _worker_main(conn, parent_pid: int, initializer: Optional[Callable[[], None]],
                 tmpdir: Optional[str] = None) -> None:
    """A worker: tasks ``(id, pickled (fn, args))`` in, ``(id, ok, value or error)`` out.
    Its temporary files go under ``tmpdir``, which the parent removes when it stops the pool
    (a worker killed in FMU code cannot remove its own)."""
    try:
        _die_with_parent(parent_pid)
        if tmpdir is not None:
            tempfile.tempdir = tmpdir
            os.environ["TMPDIR"] = tmpdir
        if initializer is not None:
            initializer()
        while True:
            try:
                msg = conn.recv()
            except (EOFError, OSError):
                return
            if msg is None:
                return
            tid, payload = msg
            try:
                fn, args = pickle.loads(payload)
                reply = (tid, True, fn(*args))
            except Exception as exc:  # noqa: BLE001 - the task's error goes to the parent
                reply = (tid, False, _picklable(exc))
            try:
                conn.send(reply)
            except (BrokenPipeError, EOFError, OSError):
                return
            except Exception as exc:  # noqa: BLE001 - a result pickle cannot carry
                conn.send((tid, False, RuntimeError(
                    f"the task's result could not be sent back: {type(exc).__name__}: {exc}")))
    except KeyboardInterrupt:  # the parent stops everything and says so: no traceback here
        pass
    finally:
        # a SIGINT (or the retry timer of interrupts._handler) that lands once the loop has
        # ended would raise in multiprocessing's bootstrap, which prints it as a traceback
        try:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            signal.signal(signal.SIGALRM, signal.SIG_IGN)
        except KeyboardInterrupt:
            signal.signal(signal.SIGINT, signal.SIG_IGN)
            signal.signal(signal.SIGALRM, signal.SIG_IGN)


# ====================================================================== parent side
@dataclass
class _Task:
    tid: int
    label: str
    payload: bytes
    timeout: Optional[float]


class _Worker:
    def __init__(self, ctx, initializer, tmpdir: Optional[str]):
        self.conn, child = ctx.Pipe(duplex=True)
        self.proc = ctx.Process(target=_worker_main,
                                args=(child, os.getpid(), initializer, tmpdir),
                                name="pza-worker", daemon=True)
        self.proc.start()
        child.close()
        self.task: Optional[_Task] = None
        self.deadline: Optional[float] = None
        self.done = 0  # tasks finished

    def run(self, task: _Task) -> None:
        self.task = task
        self.deadline = None if not task.timeout else time.monotonic() + task.timeout
        self.conn.send((task.tid, task.payload))

    def kill(self) -> None:
        try:
            self.proc.kill()
        except (OSError, ValueError, AttributeError):
            pass
        self.proc.join(5)
        self.close()

    def close(self) -> None:
        try:
            self.conn.close()
        except OSError:
            pass
        try:
            self.proc.close()
        except ValueError:  # still running: left to the kill that precedes, or to exit
            pass


class _Pool:
    """Local worker processes (see the module doc for why not ProcessPoolExecutor)."""

    def __init__(self, n: int, initializer, tasks_per_worker: Optional[int] = None,
                 preload: Tuple[str, ...] = ()):
        self.n = n
        self.initializer = initializer
        self.tasks_per_worker = tasks_per_worker
        self.preload = preload
        self.retired: List[_Worker] = []  # told to end after their last task; reaped below
        # the workers' temporary folder: removed by close(), whatever became of the workers
        self.tmpdir: Optional[str] = None
        # fork on Linux (as ProcessPoolExecutor there: nothing to import again), spawn elsewhere;
        # never forkserver, whose workers are not our children (the parent check below)
        self.ctx = multiprocessing.get_context("fork" if sys.platform.startswith("linux")
                                               else "spawn")
        self.queue: Deque[_Task] = deque()
        self.workers: List[_Worker] = []

    def submit(self, task: _Task) -> None:
        self.queue.append(task)

    def _dispatch(self) -> None:
        for w in self.workers:
            if not self.queue:
                return
            if w.task is None:
                w.run(self.queue.popleft())
        while self.queue and len(self.workers) < self.n:
            if self.tmpdir is None:
                self.tmpdir = tempfile.mkdtemp(prefix="pza_workers_")
                if self.ctx.get_start_method() == "fork":
                    for name in self.preload:  # once here, not again in each fresh worker
                        importlib.import_module(name)
            w = _Worker(self.ctx, self.initializer, self.tmpdir)
            self.workers.append(w)
            w.run(self.queue.popleft())

    def _lost(self, w: _Worker, why: str) -> Done:
        task = w.task
        self.workers.remove(w)
        w.kill()
        return Done(task.tid, task.label, error=TaskLost(f"{why} while running {task.label}"))

    def results(self) -> Iterator[Done]:
        while True:
            self._dispatch()
            busy = [w for w in self.workers if w.task is not None]
            if not busy:
                return
            deadlines = [w.deadline for w in busy if w.deadline is not None]
            wait = max(0.0, min(deadlines) - time.monotonic()) if deadlines else None
            handles: Dict[Any, _Worker] = {}
            for w in busy:
                handles[w.conn] = w
                handles[w.proc.sentinel] = w
            ready = multiprocessing.connection.wait(list(handles), wait)
            done: List[Done] = []
            for w in {id(handles[r]): handles[r] for r in ready}.values():
                got, ended = None, False
                try:
                    if w.conn.poll():
                        got = w.conn.recv()
                except (EOFError, OSError):  # the worker's end of the pipe closed: it ended
                    ended = True
                if got is not None:
                    tid, ok, value = got
                    task, w.task, w.deadline = w.task, None, None
                    w.done += 1
                    done.append(Done(tid, task.label, value=value if ok else None,
                                     error=None if ok else value))
                    if self.tasks_per_worker and w.done >= self.tasks_per_worker:
                        self._retire(w)
                elif ended or not w.proc.is_alive():
                    w.proc.join(5)
                    done.append(self._lost(w, process_end(w.proc.exitcode)))
            now = time.monotonic()
            for w in [w for w in self.workers if w.task is not None and w.deadline is not None
                      and now >= w.deadline]:
                done.append(self._lost(w, f"the process was killed after the timeout of "
                                          f"{w.task.timeout:g} s"))
            self._reap()
            self._dispatch()  # the freed workers start on the next tasks before we yield
            yield from done

    def _retire(self, w: _Worker) -> None:
        """A fresh process for the next task: ``w`` ends (nothing an FMU left in it is seen by
        the next task)."""
        self.workers.remove(w)
        try:
            w.conn.send(None)
        except (OSError, ValueError):
            pass
        self.retired.append(w)

    def _reap(self) -> None:
        for w in [w for w in self.retired if not w.proc.is_alive()]:
            self.retired.remove(w)
            w.proc.join(0)
            w.close()

    def close(self, abort: bool = False) -> None:
        self.queue.clear()
        workers, self.workers = self.workers + self.retired, []
        self.retired = []
        if abort:
            for w in workers:
                try:
                    os.kill(w.proc.pid, signal.SIGINT)  # KeyboardInterrupt outside FMU code
                except (OSError, TypeError):
                    pass
        else:
            for w in workers:
                try:
                    w.conn.send(None)
                except (OSError, ValueError):
                    pass
        end = time.monotonic() + (_GRACE if abort else 5.0)
        for w in workers:
            w.proc.join(max(0.0, end - time.monotonic()))
        for w in workers:
            if w.proc.is_alive():
                w.kill()
            else:
                w.close()
        if self.tmpdir is not None:  # what a killed worker left (its pza_check_* folder)
            shutil.rmtree(self.tmpdir, ignore_errors=True)
            self.tmpdir = None


def _probe(address: str, timeout: float) -> None:
    """Connect to a ``tcp://`` scheduler and read the first frame of its handshake (a Dask
    scheduler sends it unasked); :class:`SchedulerError` when there is no answer within
    ``timeout`` or the answer is not Dask's."""
    if not address.startswith("tcp://"):
        return  # tls://, inproc://, ...: Client's own timeout, under a deadline (below)
    hostport = address[len("tcp://"):].rstrip("/")
    host, _, port = hostport.rpartition(":")
    host = host.strip("[]") or "127.0.0.1"
    try:
        port_n = int(port)
    except ValueError:
        raise SchedulerError(f"Dask scheduler {address}: no port (expected tcp://host:port)") \
            from None
    try:
        sock = socket.create_connection((host, port_n), timeout=timeout)
    except socket.timeout:
        raise SchedulerError(f"Dask scheduler {address}: no connection within {timeout:g} s "
                             f"(--connect-timeout, {CONNECT_TIMEOUT_ENV})") from None
    except OSError as exc:
        raise SchedulerError(f"Dask scheduler {address}: cannot connect "
                             f"({exc.strerror or exc})") from None
    try:
        sock.settimeout(timeout)
        head = b""
        end = time.monotonic() + timeout
        while len(head) < 8 and time.monotonic() < end:
            chunk = sock.recv(8 - len(head))
            if not chunk:
                break
            head += chunk
    except socket.timeout:
        head = None
    except OSError as exc:
        raise SchedulerError(f"Dask scheduler {address}: the connection failed "
                             f"({exc.strerror or exc})") from None
    finally:
        sock.close()
    if head is None:
        raise SchedulerError(f"Dask scheduler {address}: accepted the connection but sent no "
                             f"handshake within {timeout:g} s; is it a Dask scheduler? "
                             f"(--connect-timeout, {CONNECT_TIMEOUT_ENV})")
    if len(head) < 8:
        raise SchedulerError(f"Dask scheduler {address}: closed the connection without a "
                             f"handshake ({head!r}); is it a Dask scheduler?")
    size = struct.unpack("<Q", head)[0]
    if not 0 < size <= _MAX_HANDSHAKE:
        raise SchedulerError(f"Dask scheduler {address}: answered {head!r}..., not a Dask "
                             "handshake (an HTTP server? a dashboard port?); give the "
                             "scheduler's own tcp:// address")


def _within(fn: Callable[[], Any], timeout: float, what: str) -> Any:
    """``fn()`` in a daemon thread; :class:`SchedulerError` when it has not returned within
    ``timeout`` (distributed's own connect timeout does not cover a silent handshake)."""
    box: Dict[str, Any] = {}

    def go() -> None:
        try:
            box["value"] = fn()
        except BaseException as exc:  # noqa: BLE001 - handed to the caller
            box["error"] = exc

    t = threading.Thread(target=go, name="pza-dask-connect", daemon=True)
    t.start()
    t.join(timeout)
    if t.is_alive():
        raise SchedulerError(f"{what}: no answer within {timeout:g} s "
                             f"(--connect-timeout, {CONNECT_TIMEOUT_ENV})")
    if "error" in box:
        exc = box["error"]
        if isinstance(exc, MemoryError):  # a length read from bytes that are not Dask's
            raise SchedulerError(f"{what}: its answer is not Dask's protocol") from None
        if isinstance(exc, (OSError, TimeoutError)):
            raise SchedulerError(f"{what}: {type(exc).__name__}: {exc}") from None
        raise exc
    return box["value"]


class _Dask:
    """The workers of an existing Dask scheduler.

    Dask cannot stop a task that runs, so a task's timeout is kept here: at most as many tasks
    are handed to the scheduler as its workers have threads (a task handed over starts at
    once, and its timeout counts from then), and a task without a result past its timeout is
    cancelled and given as a :class:`TaskLost`.  Its worker thread may go on until the FMU
    returns, so it counts as busy from then on (we cannot see when it ends); when every thread
    is held so, the tasks not yet handed over are :class:`TaskLost` too, rather than a hang.
    A task whose workers died (Dask's ``KilledWorker``) is a :class:`TaskLost`.
    """

    def __init__(self, address: str, timeout: float):
        _probe(address, timeout)
        from distributed import Client

        what = f"Dask scheduler {address}"
        self.client = _within(lambda: Client(address, timeout=timeout),
                              timeout + 5.0, what)
        self.pending: Deque[Tuple[_Task, Callable, tuple]] = deque()
        self.futures: Dict[Any, Tuple[_Task, Optional[float]]] = {}
        self.held = 0  # threads held by tasks cancelled past their timeout

    def submit(self, task: _Task, fn, args) -> None:
        self.pending.append((task, fn, args))

    def _slots(self) -> int:
        try:
            return max(1, sum(self.client.nthreads().values()))
        except Exception:  # noqa: BLE001 - a scheduler that went away: the wait below says so
            return 1

    def _dispatch(self) -> List[Done]:
        slots = self._slots() - self.held if self.pending else 0
        if self.pending and slots <= 0:
            lost = [Done(t.tid, t.label, error=TaskLost(
                f"{t.label} was not run: every thread of the Dask scheduler's workers is held "
                f"by a task cancelled past its timeout")) for t, _, _ in self.pending]
            self.pending.clear()
            return lost
        while self.pending and len(self.futures) < slots:
            task, fn, args = self.pending.popleft()
            fut = self.client.submit(fn, *args, pure=False,
                                     key=f"pza-{task.tid}-{os.urandom(4).hex()}")
            deadline = time.monotonic() + task.timeout if task.timeout else None
            self.futures[fut] = (task, deadline)
        return []

    def results(self) -> Iterator[Done]:
        from distributed import wait

        while self.pending or self.futures:
            yield from self._dispatch()
            if not self.futures:
                continue
            deadlines = [d for _, d in self.futures.values() if d is not None]
            left = max(0.0, min(deadlines) - time.monotonic()) if deadlines else None
            try:
                finished, _ = wait(list(self.futures), timeout=left,
                                   return_when="FIRST_COMPLETED")
            except TimeoutError:  # distributed's wait: none finished within ``left``
                finished = set()
            except Exception as exc:  # noqa: BLE001 - futures the scheduler cancelled
                if type(exc).__name__ != "FuturesCancelledError":
                    raise
                finished = {f for f in self.futures if f.status != "pending"}
            out: List[Done] = []
            for fut in finished:
                task, _ = self.futures.pop(fut)
                try:
                    out.append(Done(task.tid, task.label, value=fut.result()))
                except Exception as exc:  # noqa: BLE001 - a task error, a worker lost
                    if type(exc).__name__ == "KilledWorker":
                        exc = TaskLost(f"the Dask workers running {task.label} died ({exc})")
                    out.append(Done(task.tid, task.label, error=exc))
            now = time.monotonic()
            for fut, (task, deadline) in list(self.futures.items()):
                if deadline is not None and now >= deadline and fut not in finished:
                    del self.futures[fut]
                    fut.cancel()
                    self.held += 1
                    out.append(Done(task.tid, task.label, error=TaskLost(
                        f"no result after the timeout of {task.timeout:g} s on the Dask "
                        f"scheduler while running {task.label}; the task was cancelled "
                        f"(Dask cannot stop a running task: its worker may go on with it)")))
            yield from out

    def close(self, abort: bool = False) -> None:
        try:
            self.pending.clear()
            if abort and self.futures:
                self.client.cancel(list(self.futures))
            self.futures.clear()
        finally:
            self.client.close(timeout=5)


class Executor:
    """Run tasks in this process, on local worker processes or on a Dask scheduler.

    Parameters
    ----------
    workers : 0 for this process, N >= 1 for N local worker processes (capped, see
        :attr:`description`); ignored with ``scheduler``.
    scheduler : a Dask scheduler's address.
    tasks : how many tasks will be submitted (caps the worker count), when known.
    connect_timeout : seconds to reach the scheduler (:func:`connect_timeout_s`).
    option : the command-line option the worker count came from (named in the description).
    unit : what a task is, in the description of a cap ("system": "2 system(s)").
    initializer : run in each local worker before its first task
        (default :func:`orchestration.util.threads.worker_init`).
    tasks_per_worker : a local worker ends after this many tasks and a new process takes the
        next (1: each task in a fresh process, so that nothing one task's FMU left in its
        process is seen by the next); None: workers are reused.
    preload : modules the tasks import, imported in this process before the first worker
        starts, so that forked workers have them already (with ``tasks_per_worker=1`` each
        fresh worker would import them again: scipy.signal alone takes about 0.5 s).

    Use it as a context manager: leaving it on an exception (a Ctrl-C) stops every worker at
    once; leaving it normally lets idle workers end.
    """

    def __init__(self, workers: int = 0, scheduler: Optional[str] = None, *,
                 tasks: Optional[int] = None, connect_timeout: Optional[float] = None,
                 option: str = "--workers", unit: str = "task",
                 initializer: Optional[Callable[[], None]] = threads.worker_init,
                 tasks_per_worker: Optional[int] = None, preload: Tuple[str, ...] = ()):
        if workers is None or workers < 0:
            raise ValueError(f"{option} = {workers!r} must be >= 0")
        self.requested = workers
        self._next = 0
        self._here: Deque[Tuple[_Task, Callable, tuple]] = deque()
        self._pool: Optional[_Pool] = None
        self._dask: Optional[_Dask] = None
        self.capped = ""
        if scheduler:
            self.kind, self.workers = "dask", 0
            self._dask = _Dask(scheduler, connect_timeout_s(connect_timeout))
            self.description = f"on the dask.distributed scheduler {scheduler}"
            self.summary = {"executor": "dask", "scheduler": scheduler}
        elif workers == 0:
            self.kind, self.workers = "here", 0
            self.description = "in this process"
            self.summary = {"executor": "this process"}
        else:
            cores = os.cpu_count() or 1
            n = cap_workers(workers, tasks if tasks is not None else workers)
            if n < workers:
                why = [what for limit, what in ((cores, f"{cores} core(s)"),
                                                (tasks, f"{tasks} {unit}(s)"),
                                                (MAX_WORKERS, f"the limit of {MAX_WORKERS}"))
                       if limit == n]
                self.capped = f"{option} {workers} capped to {n}: {', '.join(why)}"
            self.kind, self.workers = "processes", n
            self._pool = _Pool(n, initializer, tasks_per_worker, tuple(preload))
            self.description = f"on {n} local worker process{'es' if n > 1 else ''}" + (
                f" ({self.capped})" if self.capped else "")
            self.summary = {"executor": "local processes", "workers": n,
                            "requested": workers}

    # ------------------------------------------------------------------ tasks
    def submit(self, fn: Callable, *args, label: str = "", timeout: Optional[float] = None) \
            -> int:
        """Queue ``fn(*args)`` (a module-level function: it is pickled for the workers);
        return its task number.  ``timeout`` [s] (not in this process): past it, a local
        worker is killed, a Dask task cancelled, and the task's result is a
        :class:`TaskLost`."""
        tid, self._next = self._next, self._next + 1
        label = label or f"task {tid}"
        if self.kind == "here":
            self._here.append((_Task(tid, label, b"", timeout), fn, args))
        elif self.kind == "processes":
            self._pool.submit(_Task(tid, label, pickle.dumps((fn, args)), timeout))
        else:
            self._dask.submit(_Task(tid, label, b"", timeout), fn, args)
        return tid

    def results(self) -> Iterator[Done]:
        """Every submitted task's :class:`Done` as it completes (also those submitted while
        this iterates); in this process, in the order of submission.  A task's exception is
        its ``error``; an interrupt propagates (the workers are stopped)."""
        try:
            if self.kind == "here":
                while self._here:
                    task, fn, args = self._here.popleft()
                    try:
                        value = fn(*args)
                    except Exception as exc:  # noqa: BLE001 - the task's error, as elsewhere
                        yield Done(task.tid, task.label, error=exc)
                    else:
                        yield Done(task.tid, task.label, value=value)
            elif self.kind == "processes":
                yield from self._pool.results()
            else:
                yield from self._dask.results()
        except BaseException:
            self.close(abort=True)
            raise

    def close(self, abort: bool = False) -> None:
        """Stop the workers: at once with ``abort`` (SIGINT, SIGKILL after a second), else
        after they finish (idle ones end at once).  A second interrupt meanwhile is held
        until they are stopped."""
        blocked = _block_sigint()
        try:
            self._here.clear()
            if self._pool is not None:
                self._pool.close(abort=abort)
            if self._dask is not None:
                self._dask.close(abort=abort)
        finally:
            if blocked:
                signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})

    def __enter__(self) -> "Executor":
        return self

    def __exit__(self, tp, value, tb) -> None:
        self.close(abort=tp is not None)


def _block_sigint() -> bool:
    """Hold SIGINT in this thread (the main thread receives it) while the workers stop."""
    if threading.current_thread() is not threading.main_thread() or \
            not hasattr(signal, "pthread_sigmask"):
        return False
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    return True
