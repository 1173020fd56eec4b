"""The time loop of a run: a stepper, an optional adaptive mesh, and observers.

``TimeLoop(disc, observers, mesh).run(state, times)`` advances the state to each output time
(k, t_k) of ``times``. First each observer's ``begin`` is called; after every accepted step each
observer's ``step``, in the order given (an observer that reads another's record names its class
in ``follows``, and the loop refuses an order that breaks that); if the
mesh is then due, it follows the state before the next step (``AdaptiveMesh``) and each
observer's ``remeshed`` is called; at every output time each observer's ``output``. A stop
asked for by a signal lands after a step (``errors.check_stop``), never inside one; ``latest``
is then the last accepted state, whatever stopped the loop.
"""
from __future__ import annotations

from typing import Iterable

from ..errors import check_stop
from ..solver.timestep import State, StepReport
from .adaptive import Adaptation, AdaptiveMesh, Discretization


class Observer:
    """What watches a ``TimeLoop``; each hook may be left out. ``follows``: the observer classes
    whose records this one reads, which must stand before it where they are present.

    Attributes
    ----------
    follows : tuple of type
        The observer classes whose records this one reads.
    """

    follows: tuple[type, ...] = ()

    def begin(self, loop: "TimeLoop", state: State) -> None:
        """Before the first step (the state a run starts or continues from)."""

    def step(self, loop: "TimeLoop", state: State, report: StepReport) -> None:
        """After an accepted step."""

    def remeshed(self, loop: "TimeLoop", adaptation: Adaptation) -> None:
        """After the state moved to a new mesh (``loop.disc``)."""

    def output(self, loop: "TimeLoop", k: int, state: State) -> None:
        """At the output time t_k (state.t == t_k)."""


def output_times(interval: float, t_end: float, start: int = 0):
    """(k, k interval) for k = start, start + 1, ... below t_end, then (k, t_end)."""
    k = start
    while k * interval < t_end - 1e-9 * interval:
        yield k, k * interval
        k += 1
    yield k, t_end


class TimeLoop:
    """BDF2 steps through output times, with observers and an optional adaptive mesh.

    Parameters
    ----------
    disc : Discretization
        The mesh, its system and stepper (the loop's ``disc`` follows an adaptive mesh).
    observers : iterable of Observer
        In the order they are called, which their ``follows`` must allow (else ValueError).
    mesh : AdaptiveMesh, optional
        Adapt the mesh when it is due (None: a fixed mesh).
    """

    def __init__(self, disc: Discretization, observers: Iterable[Observer] = (), mesh: AdaptiveMesh | None = None):
        self.disc, self.observers, self.mesh = disc, list(observers), mesh
        self.latest: State | None = None
        for i, o in enumerate(self.observers):
            late = [type(b).__name__ for b in self.observers[i + 1:] if isinstance(b, o.follows)]
            if late:
                raise ValueError(f"TimeLoop: {type(o).__name__} reads the record of {', '.join(late)}, which must"
                                 " stand before it among the observers")

    def run(self, state: State, times: Iterable[tuple[int, float]]) -> State:
        self.latest = state
        for o in self.observers:
            o.begin(self, state)
        check_stop()  # one noted before this loop began (the previous run of a sweep)
        for k, t_out in times:
            while t_out > state.t + 1e-12 * max(1.0, t_out):
                # due after the last step (advance paused there, or it reached an output time, or
                # the run was stopped there and continues now): the mesh follows before the next
                if self.mesh is not None and self.mesh.pending:
                    self.disc, state, done = self.mesh.adapt(self.disc, state)
                    self.latest = state
                    for o in self.observers:
                        o.remeshed(self, done)
                state = self.disc.stepper.advance(state, t_out, self._after_step)
            for o in self.observers:
                o.output(self, k, state)
        return state

    def _after_step(self, state: State, report: StepReport) -> bool:
        for o in self.observers:
            o.step(self, state, report)
        self.latest = state
        due = self.mesh is not None and self.mesh.due(self.disc, state.u)
        check_stop()  # the observers' records and the latest state agree
        return due
