"""Commissioning the real mechanism (issue #9): scan the bus, parameter sets as DCF files, guided tests, twin check.

Pure host side: every function talks to the drives through a python ``canopen`` Network, as to real EPOS2s,
so the same call works on a :class:`hil.host.lockstep.LockstepNetwork` (simulated time) and on a real bus.
Waiting goes through a :class:`~hil.commission.pacing.Pacer` (simulated time in lockstep, the wall clock
otherwise). The workflow is in ``docs/commissioning.md``.

Modules: :mod:`.pacing` (time), :mod:`.scan` (find the nodes, identity and errors), :mod:`.dcf` (export,
download with verification, store, derive from a scenario), :mod:`.guided` (current step, velocity step,
position sweep, heartbeat loss), :mod:`.fit` (least-squares estimates of R, L, J, b), :mod:`.twin` (the same
test on the machine and on the emulator configured from the same DCF), :mod:`.cli` (``commission``).
"""
