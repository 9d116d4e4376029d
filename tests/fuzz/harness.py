"""Run one fuzz case in a forked child under a memory and time budget, and judge it.

Each case is a thunk (a function of no arguments). :func:`run_case` forks:
the child inherits everything already imported (so a case costs a fork,
not an interpreter start), lowers its own ``RLIMIT_AS`` to what it has plus
:data:`MEMORY_BUDGET`, snapshots the process-wide state, runs the thunk with
warnings silenced, snapshots again and writes an :class:`Outcome` to a file.
The parent kills the child (by its pid) when it outlives :data:`TIME_BUDGET`
and reports a hang; a child that dies without writing is a crash (a
segfault, or the kernel refusing memory outside Python's reach).

The invariant (:func:`violation`): the call returns a result with no NaN
anywhere in it, or raises a ``ValueError`` (subclasses included) whose
message names the file (readers) or the argument (core); anything else (a
``TypeError``, a ``MemoryError``, a hang, a NaN, a changed BLAS thread
count, ``np.geterr()`` or warnings filters) breaks it.
"""

from __future__ import annotations

import dataclasses
import faulthandler
import os
import pickle
import resource
import signal
import sys
import tempfile
import time
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np

#: Address space a case may add to what the process already maps (bytes).
MEMORY_BUDGET = 1 << 30
#: Wall-clock seconds a case may take (the machine is shared and slow).
TIME_BUDGET = 60.0


@dataclass
class Outcome:
    """What one call did."""

    status: str  # "ok", "raised", "hang", "crash"
    error: str = ""  # exception class name
    mro: tuple[str, ...] = ()  # its class and base-class names
    value_error: bool = False  # isinstance(exc, ValueError)
    message: str = ""
    nan_at: str = ""  # where the result holds a NaN
    state: list[str] = field(default_factory=list)  # process-wide state that changed
    seconds: float = 0.0
    detail: str = ""

    def summary(self) -> str:
        """``TypeError: start of the message`` (or what else happened), for tables and asserts."""
        if self.status == "raised":
            first = self.message.strip().splitlines()[0] if self.message.strip() else ""
            return f"{self.error}: {first[:90]}"
        if self.status == "ok":
            return f"result with NaN at {self.nan_at}" if self.nan_at else "valid result"
        return f"{self.status}: {self.detail}"


def _vm_size() -> int:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmSize:"):
                return int(line.split()[1]) * 1024
    return 0


def process_state() -> dict:
    """What a call must leave as it found it."""
    from threadpoolctl import threadpool_info

    return {
        "threadpools": sorted((p.get("internal_api"), p.get("num_threads")) for p in threadpool_info()),
        "np.geterr": sorted(np.geterr().items()),
        "warnings.filters": [repr(f) for f in warnings.filters],
        "recursionlimit": sys.getrecursionlimit(),
        "cwd": os.getcwd(),
        "print options": sorted((k, repr(v)) for k, v in np.get_printoptions().items()),
    }


def find_nan(obj, where: str = "result", depth: int = 0, seen: set | None = None) -> str:
    """Where ``obj`` holds a NaN (``""`` when nowhere), walking containers and our own objects."""
    seen = set() if seen is None else seen
    if depth > 8 or id(obj) in seen:
        return ""
    seen.add(id(obj))
    if isinstance(obj, (bool, int, str, bytes)) or obj is None:
        return ""
    if isinstance(obj, (float, complex, np.number)):
        return where if np.isnan(obj) else ""
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind in "fc":
            return f"{where} {np.argwhere(np.isnan(obj))[0].tolist()}" if np.isnan(obj).any() else ""
        if obj.dtype.kind == "O":
            for i, item in enumerate(obj.ravel()[:10000]):
                hit = find_nan(item, f"{where}[{i}]", depth + 1, seen)
                if hit:
                    return hit
        return ""
    if isinstance(obj, Mapping):
        items = list(obj.items())
    elif isinstance(obj, (list, tuple)):
        items = list(enumerate(obj))
    elif dataclasses.is_dataclass(obj):
        items = [(f.name, getattr(obj, f.name, None)) for f in dataclasses.fields(obj)]
    elif hasattr(obj, "n_points") and hasattr(obj, "point_data"):  # pyvista data set
        items = [("points", np.asarray(obj.points))]
        for kind in ("point_data", "cell_data", "field_data"):
            data = getattr(obj, kind)
            items += [(f"{kind}[{k!r}]", np.asarray(data[k])) for k in data
                      if np.asarray(data[k]).dtype.kind in "fc"]
    elif hasattr(obj, "n_blocks") and hasattr(obj, "keys"):  # pyvista MultiBlock
        items = [(i, obj[i]) for i in range(obj.n_blocks)]
    elif type(obj).__module__.split(".")[0] in ("sectiontps", "filters") and hasattr(obj, "__dict__"):
        items = list(vars(obj).items())
    else:
        return ""
    for key, value in items[:10000]:
        hit = find_nan(value, f"{where}[{key!r}]" if not isinstance(key, str) else f"{where}.{key}",
                       depth + 1, seen)
        if hit:
            return hit
    return ""


def _child(fn: Callable[[], object], out_path: str, memory: int) -> None:
    faulthandler.disable()  # a crash is reported as one (its signal), not as a traceback on the terminal
    hard = resource.getrlimit(resource.RLIMIT_AS)[1]
    limit = _vm_size() + memory
    if hard != resource.RLIM_INFINITY:
        limit = min(limit, hard)
    resource.setrlimit(resource.RLIMIT_AS, (limit, hard))
    before = process_state()
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        inside = [repr(f) for f in warnings.filters]
        try:
            result = fn()
        except BaseException as exc:  # the point: every exception type is recorded
            try:
                message = str(exc)
            except BaseException as inner:  # e.g. an int too long to print
                message = f"<str() failed: {type(inner).__name__}>"
            outcome = Outcome("raised", type(exc).__name__, tuple(c.__name__ for c in type(exc).__mro__),
                              isinstance(exc, ValueError), message[:2000])
        else:
            outcome = Outcome("ok", nan_at=find_nan(result))
        if [repr(f) for f in warnings.filters] != inside:
            outcome.state.append("warnings.filters changed")
    outcome.seconds = time.perf_counter() - start
    after = process_state()
    outcome.state += [f"{key} changed: {before[key]} -> {after[key]}"
                      for key in before if before[key] != after[key]]
    with open(out_path, "wb") as fh:
        pickle.dump(outcome, fh)


def run_case(fn: Callable[[], object], *, timeout: float = TIME_BUDGET,
             memory: int = MEMORY_BUDGET) -> Outcome:
    """Run ``fn()`` in a forked child within the budgets and say what it did."""
    fd, out_path = tempfile.mkstemp(prefix="sectiontps-fuzz-", suffix=".pickle")
    os.close(fd)
    sys.stdout.flush()
    sys.stderr.flush()
    try:
        pid = os.fork()
        if pid == 0:  # the child: never return into pytest
            code = 0
            try:
                _child(fn, out_path, memory)
            except BaseException:
                code = 3
            finally:
                os._exit(code)
        start = time.monotonic()
        while True:
            done, status = os.waitpid(pid, os.WNOHANG)
            if done:
                break
            if time.monotonic() - start > timeout:
                os.kill(pid, signal.SIGKILL)
                os.waitpid(pid, 0)
                return Outcome("hang", detail=f"still running after {timeout:.0f} s",
                               seconds=time.monotonic() - start)
            time.sleep(0.005)
        if os.path.getsize(out_path):
            with open(out_path, "rb") as fh:
                return pickle.load(fh)
        how = (f"killed by signal {os.WTERMSIG(status)}" if os.WIFSIGNALED(status)
               else f"exit status {os.WEXITSTATUS(status)}")
        return Outcome("crash", detail=how, seconds=time.monotonic() - start)
    finally:
        os.unlink(out_path)


def violation(outcome: Outcome, names: tuple[str, ...] = (), *, expect: str = "either",
              error: str = "ValueError") -> str:
    """Why ``outcome`` breaks the invariant (``""`` when it keeps it).

    ``names``: what the message must mention when it raises: the file
    (readers) or the argument (core); any one of them will do. ``expect``:
    ``"fail"`` when no answer is right (complex coordinates, duplicate
    landmarks, an ambiguous file name), ``"result"`` when the input is fine
    and an error is wrong (coordinates in other units), ``"either"``.
    ``error``: the exception class (or a base) it must raise (``FilterError``
    for the filters).
    """
    if outcome.state:
        return "changed process-wide state: " + "; ".join(outcome.state)
    if outcome.status == "ok":
        if outcome.nan_at:
            return f"a NaN in the result at {outcome.nan_at}"
        return "accepted silently (a result where only an error is right)" if expect == "fail" else ""
    if outcome.status != "raised":
        return outcome.summary()
    if error not in outcome.mro:
        return f"not a {error}: {outcome.summary()}"
    if expect == "result":
        return f"refused a valid input: {outcome.summary()}"
    if names and not any(name.lower() in outcome.message.lower() for name in names):
        return f"the message names none of {list(names)}: {outcome.summary()}"
    return ""
