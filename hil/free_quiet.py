"""Quiet ticks of drives on free shafts in one compiled call, for a :class:`~hil.scheduler.Scheduler`.

A drive with its default free shaft (no ``attach_shaft``: the motor integrates its own rotor) spends most ticks
on its 10 kHz current loop alone: no frame arrives, nothing is due, no 1 kHz task runs
(``epos.EposDrive.begin_quiet_ticks``). A scheduler whose drives are all such :class:`epos.EposDrive` objects (the
drives of ``hil.cli emulate --nodes``, of :func:`hil.serve.serve_drives`, of a lockstep run) gets a
:class:`FreeQuietGroup`, and :meth:`Scheduler.run_quiet <hil.scheduler.Scheduler.run_quiet>` hands it the
stretches in which no frame is on its way: their ticks run in :func:`hil.drive_kernels.free_quiet_ticks` (numba),
with the bits of ticking one by one. This is the free-shaft twin of a co-simulation's quiet ticks
(:meth:`hil.cosim.CoSimulation.run_quiet_ticks`); like those it is on by default only where the kernels compile
(``EPOS_HIL_NO_JIT`` unset), because the Python kernel is slower than ticking one by one.

Loading the compiled kernel (importing numba and its first call, even from numba's cache) takes a second or
so once per process. A co-simulation pays it while its machine is built; free drives are built in no time, and
the command line serves them as soon as it has said so (``emulating ...``), with a host free to talk to them at
once. So the first group of a process loads the kernel in a background thread and the drives tick the ordinary
way meanwhile: :meth:`FreeQuietGroup.run_quiet_ticks` returns 0 until the kernel is ready (the results are the
same bits either way; a real-time loop shares the interpreter with the loading and runs late for that time). :meth:`Scheduler.run_until <hil.scheduler.Scheduler.run_until>` (lockstep) waits for it,
so that a lockstep run takes the same path from its first tick; :meth:`FreeQuietGroup.wait_ready` does so for
other callers.
"""

from __future__ import annotations

import importlib.util
import os
import sys
import threading
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from epos.drive import FREE_QUIET_FIELDS, SLOW_TICK_US, TICK_US, EposDrive
from epos.frames import CanFrame

__all__ = ["FreeQuietGroup"]

#: ``plant._jit.NO_JIT_VARIABLE``, read here without importing :mod:`plant._jit` (which imports numba).
_NO_JIT_VARIABLE = "EPOS_HIL_NO_JIT"

QuietLoop = Callable[[Any, Any, int], int]


def _jit_expected() -> bool:
    """Whether :data:`plant._jit.JIT_ENABLED` is (or will be) True, decided without importing numba."""
    jit = sys.modules.get("plant._jit")
    if jit is not None:
        return bool(jit.JIT_ENABLED)
    if os.environ.get(_NO_JIT_VARIABLE, "") not in ("", "0"):
        return False
    return importlib.util.find_spec("numba") is not None


class _CompiledLoop:
    """:func:`hil.drive_kernels.free_quiet_ticks`, compiled (or loaded from numba's cache) once per process in a
    background thread."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._thread: threading.Thread | None = None
        self._done = threading.Event()
        self.loop: QuietLoop | None = None  # set when done, if the kernel compiled
        self.error: BaseException | None = None

    def start(self) -> None:
        """Start loading it (once)."""
        with self._lock:
            if self._thread is None:
                self._thread = threading.Thread(target=self._load, name="epos-hil-free-quiet-jit")
                self._thread.start()

    def _load(self) -> None:
        try:
            from plant._jit import JIT_ENABLED

            from .drive_kernels import free_quiet_ticks

            if JIT_ENABLED:
                drv = np.zeros((1, FREE_QUIET_FIELDS))
                free_quiet_ticks(drv, np.zeros_like(drv), 0)  # compiles, or loads numba's cache
                self.loop = free_quiet_ticks
        except BaseException as exc:  # kept for wait_ready, which raises it in the caller's thread
            self.error = exc
        finally:
            self._done.set()

    @property
    def done(self) -> bool:
        return self._done.is_set()

    def wait(self, timeout_s: float | None = None) -> bool:
        """Wait until it is loaded; False if not started or not loaded within ``timeout_s``."""
        if self._thread is None:
            return False
        return self._done.wait(timeout_s)


_COMPILED = _CompiledLoop()


class FreeQuietGroup:
    """Runs stretches of quiet ticks of free-shaft :class:`epos.EposDrive` drives in one compiled call.

    Parameters
    ----------
    drives : sequence of EposDrive
        The scheduler's drives, in its order (all of them: a tick runs here for every drive or for none).
    quiet_ticks : bool or None, default None
        ``None``: run only with the compiled kernel; ``True``: with the Python kernel where it does not compile
        (``EPOS_HIL_NO_JIT``); ``False``: never (:meth:`run_quiet_ticks` returns 0).

    Attributes
    ----------
    ports : tuple of EposDrive
        The drives (the scheduler checks that they are all of its drives).
    quiet_ticks : bool or None
        As the parameter; may be changed between ticks.
    last_tick_frames : list of (int, CanFrame)
        The frames the drives made at the last tick of a stretch: those that the frames taken in at its first tick
        made (a SYNC's TxPDOs; the stretch is then one tick), and those of a tick at a whole millisecond (its 1 kHz
        tasks and services run after the kernel, in ``end_quiet_ticks``), as ``(node_id, frame)`` in the drives'
        order; the scheduler sends them as that tick's and empties the list.
    frames_in_node_order : bool
        Whether the drives' order is ascending node IDs, so that :attr:`last_tick_frames` come in node-ID order
        (the scheduler sorts them otherwise).
    min_ticks : int
        The shortest stretch worth running here (default 2): handing the drives' state over (``begin_quiet_ticks``
        and ``end_quiet_ticks``, which rewrite a row's constant columns only when they change) still costs about
        as much as one tick of the drives' own, so a single tick is left to the ordinary way. The results are the
        same bits whatever it is.
    """

    min_ticks: int = 2

    def __init__(self, drives: Sequence[EposDrive], *, quiet_ticks: bool | None = None) -> None:
        self.ports: tuple[EposDrive, ...] = tuple(drives)
        self.quiet_ticks = quiet_ticks
        self.last_tick_frames: list[tuple[int, CanFrame]] = []
        node_ids = [drive.node_id for drive in self.ports]
        self.frames_in_node_order: bool = node_ids == sorted(node_ids)
        n = len(self.ports)
        self._drv = np.zeros((n, FREE_QUIET_FIELDS))
        self._scratch = np.zeros_like(self._drv)
        # One memoryview per drive's row, kept: a drive writes its constants into a row only when the row object
        # (or what they come from) changes, and fills and reads a memoryview of float64 with a struct call a block.
        self._rows = [memoryview(self._drv[i]) for i in range(n)]
        self._loop: QuietLoop | None = None  # the kernel, once it is ready
        if quiet_ticks is not False:
            if _jit_expected():
                _COMPILED.start()
            elif quiet_ticks:
                from .drive_kernels import free_quiet_ticks  # the Python kernel: numba is not imported

                self._loop = free_quiet_ticks

    @classmethod
    def for_drives(cls, drives: Sequence[Any], *, quiet_ticks: bool | None = None) -> FreeQuietGroup | None:
        """A group for ``drives`` if they are all plain :class:`epos.EposDrive` objects on free shafts, else ``None``.

        ``None`` too when ``quiet_ticks`` is False, or None where the kernels do not compile. A subclass of
        ``EposDrive`` is left out (it may change the tick the kernel repeats); so is a drive whose shaft belongs
        to an external model (a co-simulation has its own group).
        """
        if quiet_ticks is False or (quiet_ticks is None and not _jit_expected()) or not drives:
            return None
        if any(type(d) is not EposDrive or d.external_shaft for d in drives):
            return None
        return cls(drives, quiet_ticks=quiet_ticks)

    @property
    def ready(self) -> bool:
        """Whether :meth:`run_quiet_ticks` has its kernel (it returns 0 until then)."""
        return self._kernel() is not None

    def wait_ready(self, timeout_s: float | None = None) -> bool:
        """Wait until the kernel is loaded (or it is clear that there is none); return :attr:`ready`.

        Raises
        ------
        RuntimeError
            If loading the compiled kernel failed (from that error).
        """
        if self._loop is None and self.quiet_ticks is not False and _COMPILED.wait(timeout_s):
            if _COMPILED.error is not None:
                raise RuntimeError("the free-shaft quiet-tick kernel did not load") from _COMPILED.error
        return self.ready

    def _kernel(self) -> QuietLoop | None:
        loop = self._loop
        if loop is None and self.quiet_ticks is not False and _COMPILED.done:
            loop = _COMPILED.loop
            if loop is None and self.quiet_ticks and _COMPILED.error is None:
                from .drive_kernels import free_quiet_ticks  # numba did not import after all: the Python kernel

                loop = free_quiet_ticks
            self._loop = loop
        return loop

    def run_quiet_ticks(self, now_us: int, max_ticks: int) -> int:
        """Run up to ``max_ticks`` quiet ticks from ``now_us`` for every drive; return how many ran (maybe 0).

        The caller (:meth:`hil.scheduler.Scheduler.run_quiet`) makes sure that no frame is on its way and has
        delivered those due at ``now_us``; each drive takes them in and says how many of the ticks are quiet for it
        (``begin_quiet_ticks``, 0 for a drive whose shaft is not free any more), the kernel runs the stretch and
        stops before a tick that would trip the over-current protection or switch the I2t limit, and the drives
        take their state back (``end_quiet_ticks``; at a whole millisecond, the last tick's 1 kHz tasks, whose
        frames go to :attr:`last_tick_frames`). 0: run the next tick the ordinary way (also while the kernel is
        still loading).
        """
        # Never past the next whole millisecond (the drives' 1 kHz tasks after it; begin_quiet_ticks says so too).
        ticks = min(max_ticks, (-now_us % SLOW_TICK_US) // TICK_US + 1)
        if self.quiet_ticks is False or ticks < self.min_ticks:
            return 0
        loop = self._loop
        if loop is None:
            loop = self._kernel()
            if loop is None:
                return 0
        for drive, row in zip(self.ports, self._rows):
            ticks = drive.begin_quiet_ticks(now_us, ticks, row)
            if ticks <= 0:
                return 0
        ran = int(loop(self._drv, self._scratch, ticks))
        if ran:
            made = self.last_tick_frames
            for drive, row in zip(self.ports, self._rows):  # the rows the kernel left its results in
                frames = drive.end_quiet_ticks(now_us, ran, row)
                if frames:  # the last tick's: the frames taken in made them, or its 1 kHz tasks and services did
                    made.extend([(drive.node_id, frame) for frame in frames])
        return ran
