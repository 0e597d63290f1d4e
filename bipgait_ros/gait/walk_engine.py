"""The walk engine: speed commands in, verified steps appended to a walk out (issue 10).

After bitbots_quintic_walk's ``WalkEngine`` (an explicit state, a request in and a
response out, stepped by the caller's clock), but every step is an optimal, verified
step of the model (``gait.steps``) instead of an interpolated one:

* **state** (:class:`EngineState`), a function of the walk and the stream time: ``idle``
  (at rest, or nothing to walk), ``start_step``, ``walking`` (cycle and transition
  steps), ``stop_step``;
* **request** (:class:`SpeedRequest`: a speed command and the stream time it was given
  at) in, **response** (:class:`SpeedResponse`: accepted, or refused with the reason;
  the step index and stream time at which the new speed starts; the planned steps) out;
* :meth:`WalkEngine.advance` is called by the stream with the stream time it needs steps
  up to; it appends verified steps to :attr:`WalkEngine.walk` (``gait.walk.Walk``:
  append-only, junctions checked), so appending never touches what has been streamed.

Rules (issue 10). The current step always finishes as planned. A new speed's steps (a
*route*: transitions, or a start from rest, or a stop into rest) are asked of a
:class:`StepSource`, which solves them off the stream thread (a worker process); the
change starts at the first step boundary for which its route is ready when the stream
commits the next step (``horizon_s`` before the boundary), else at a later one: until
then the walk keeps appending cycle steps of the current speed. Zero speed stops at the
next possible step into the rest stance; a non-zero speed from rest starts walking with
a start step. A speed out of range or NaN is refused with what is valid. A route that
cannot be solved, is not solved within ``solve_timeout_s``, or does not continue the
walk (a junction beyond tolerance) is dropped: the walk keeps the current gait and the
response says why. A later command supersedes one whose route is not yet walked.
"""
from __future__ import annotations

import bisect
import enum
import math
import threading
import time
from concurrent.futures import Future
from dataclasses import dataclass, field, replace
from typing import Callable, Protocol

from bipgait_ros.gait.steps import Step
from bipgait_ros.gait.walk import Walk, WalkError


class EngineState(str, enum.Enum):
    IDLE = "idle"
    START_STEP = "start_step"
    WALKING = "walking"
    STOP_STEP = "stop_step"


_STATE_OF_KIND = {"start": EngineState.START_STEP, "cycle": EngineState.WALKING,
                  "transition": EngineState.WALKING, "stop": EngineState.STOP_STEP}


@dataclass(frozen=True)
class SpeedRequest:
    """A speed command (m/s; 0 = stop) given at stream time ``time`` (s into the walk)."""

    speed: float
    time: float = 0.0


@dataclass(frozen=True)
class PlannedStep:
    """A step of the walk from the current one on. ``committed``: in the walk (it will
    be streamed as it is); otherwise a step of a route being solved or waiting for its
    boundary (``duration`` and ``start_time`` NaN while it is being solved)."""

    index: int
    kind: str
    from_speed: float
    to_speed: float
    start_time: float
    duration: float
    step_length: float
    committed: bool


@dataclass(frozen=True)
class SpeedResponse:
    """The engine's answer to a :class:`SpeedRequest`.

    ``speed``: the commanded speed on the solver's grid; ``start_step`` / ``start_time``:
    the walk's step index and stream time at which the change starts (its first route
    step), -1 / NaN if not accepted; ``planned``: the planned steps at the answer."""

    accepted: bool
    reason: str
    speed: float = math.nan
    start_step: int = -1
    start_time: float = math.nan
    planned: tuple = ()


@dataclass(frozen=True)
class Route:
    """What a :class:`StepSource` solves for a speed change: the steps from the end of
    the current gait (``from_speed``; 0 = rest) into the new one, and the new gait's
    cycle step (None when the route ends at rest)."""

    from_speed: float
    to_speed: float
    steps: tuple
    cycle: Step | None


class StepSource(Protocol):
    """Where the engine's steps come from (``service.walk_steps.WalkStepSource``)."""

    def check_speed(self, speed) -> float:
        """The speed on the grid, or ValueError saying what is valid (0 = stop)."""

    def route(self, from_speed: float, to_speed: float) -> Future:
        """A future of the :class:`Route` (exception: why there is none)."""

    def cancel(self, future: Future) -> None:
        """Stop solving ``future`` if that is possible (it is no longer wanted)."""


def _done(response: SpeedResponse) -> Future:
    f: Future = Future()
    f.set_result(response)
    return f


def _said_rounded(answer: Future, asked: float, speed: float) -> Future:
    """``answer`` whose reason begins by saying that the command ``asked`` is walked as
    ``speed``, the nearest speed of the walk's grid (its cycles and stored steps)."""
    out: Future = Future()

    def relay(f: Future) -> None:
        if f.exception() is not None:
            out.set_exception(f.exception())
            return
        r = f.result()
        out.set_result(replace(r, reason=f"{asked:g} m/s is walked as {speed:.2f} m/s (the nearest speed of "
                                         f"the walk's grid); {r.reason}"))

    answer.add_done_callback(relay)
    return out


@dataclass
class _Pending:
    """The route being solved toward ``target`` and the answers waiting for it."""

    target: float
    from_speed: float
    future: Future
    started: float
    waiting: list = field(default_factory=list)


class WalkEngine:
    """Speed commands -> a walk of verified steps (module doc).

    ``horizon_s``: how long before a step boundary the next step is committed (the
    stream's look-ahead; a route ready later starts one step later).
    ``solve_timeout_s``: a route not solved by then is dropped (None: wait for it).
    ``on_change(event)``: called (outside the lock) after every change of plan: a command
    accepted or refused, a route ready, scheduled, failed.
    """

    def __init__(self, source: StepSource, horizon_s: float = 0.15, solve_timeout_s: float | None = None,
                 on_change: Callable[[str], None] = lambda event: None, clock=time.monotonic):
        self.source = source
        self.horizon_s = float(horizon_s)
        self.solve_timeout_s = solve_timeout_s
        self.on_change = on_change
        self.clock = clock
        self.walk = Walk()
        self.speed = 0.0        # cycle speed at the end of the committed walk (0: rest)
        self.time = 0.0         # the latest stream time seen (s into the walk)
        self.last_event = "idle"
        self._cycle: Step | None = None
        self._pending: _Pending | None = None
        self._lock = threading.RLock()
        self._start_times: list[float] = []
        self._duration = 0.0

    # ----------------------------------------------------------------- queries
    @property
    def target(self) -> float:
        with self._lock:
            return self._pending.target if self._pending is not None else self.speed

    @property
    def start_times(self) -> list:
        """Walk time at which each committed step starts (s)."""
        return self._start_times

    @property
    def duration(self) -> float:
        """Walk time at the end of the committed steps (s); kept, not summed."""
        return self._duration

    def snapshot(self) -> tuple[list, list]:
        """(the committed steps, their start times), copied together."""
        with self._lock:
            return list(self.walk.steps), list(self._start_times)

    @property
    def ended(self) -> bool:
        """The walk has steps and ends at rest (its last step is a stop step)."""
        return bool(self.walk.steps) and self.walk.steps[-1].kind == "stop"

    def step_index(self, t: float) -> int:
        """Index of the step streamed at time ``t`` (the later one at a junction); -1 if
        the walk is empty, len(steps) past its end."""
        with self._lock:
            if not self.walk.steps:
                return -1
            if t >= self.duration:
                return len(self.walk.steps) if self.ended else len(self.walk.steps) - 1
            return bisect.bisect_right(self._start_times, t) - 1

    def state(self, t: float | None = None) -> EngineState:
        t = self.time if t is None else t
        with self._lock:
            k = self.step_index(t)
            if k < 0 or k >= len(self.walk.steps):
                return EngineState.IDLE
            return _STATE_OF_KIND[self.walk.steps[k].kind]

    def current_speed(self, t: float | None = None) -> float:
        """Mean speed of the step streamed at ``t`` (0 at rest)."""
        t = self.time if t is None else t
        with self._lock:
            k = self.step_index(t)
            if k < 0 or k >= len(self.walk.steps):
                return 0.0
            return float(self.walk.steps[k].speed)

    def planned(self, t: float | None = None) -> tuple:
        """The steps from the one streamed at ``t`` on: committed ones, then the pending
        route's (solved: its steps; being solved: one entry of unknown duration)."""
        t = self.time if t is None else t
        with self._lock:
            out = []
            first = max(self.step_index(t), 0)
            for k in range(first, len(self.walk.steps)):
                s = self.walk.steps[k]
                out.append(PlannedStep(k, s.kind, s.from_speed, s.to_speed, self._start_times[k], s.step_time,
                                       s.step_length, True))
            p = self._pending
            if p is not None:
                k, start = len(self.walk.steps), self.duration
                route = p.future.result() if p.future.done() and p.future.exception() is None else None
                if route is None:
                    kind = "start" if p.from_speed == 0.0 else "stop" if p.target == 0.0 else "transition"
                    out.append(PlannedStep(k, kind, p.from_speed, p.target, math.nan, math.nan, math.nan, False))
                else:
                    for s in route.steps:
                        out.append(PlannedStep(k, s.kind, s.from_speed, s.to_speed, start, s.step_time,
                                               s.step_length, False))
                        k, start = k + 1, start + s.step_time
            return tuple(out)

    # ----------------------------------------------------------------- requests
    def begin(self, cycle: Step, until: float = 0.0) -> None:
        """Start a new walk of ``cycle`` repeated, covering stream times up to ``until``
        (taking over a stream of that cycle looped from its start: a looped period is
        the walk of its cycle repeated, sample for sample)."""
        with self._lock:
            self._drop_pending("the walk was restarted")
            self.walk, self._start_times, self._duration = Walk(), [], 0.0
            self.speed, self._cycle, self.time = float(cycle.to_speed), cycle, float(until)
            self._append(cycle)
            self._fill(until)
            self.last_event = f"walking at {self.speed:.2f} m/s"
        self.on_change(self.last_event)

    def reset(self, reason: str) -> None:
        """Forget the walk (its stream stopped): idle, at rest, nothing pending."""
        with self._lock:
            self._drop_pending(reason)
            self.walk, self._start_times, self._duration = Walk(), [], 0.0
            self.speed, self._cycle, self.time = 0.0, None, 0.0
            self.last_event = reason
        self.on_change(reason)

    def command(self, request: SpeedRequest) -> Future:
        """A future of the :class:`SpeedResponse`: done at once for a refusal or a speed
        already walked; otherwise when the change is committed to the walk (or fails, or
        is superseded)."""
        try:
            speed = self.source.check_speed(request.speed)
        except ValueError as exc:
            return self._refuse(f"refused: {exc}")
        answer = self._command(speed, request.time)
        return answer if speed == request.speed else _said_rounded(answer, request.speed, speed)

    def _command(self, speed: float, at: float) -> Future:
        with self._lock:
            self.time = max(self.time, float(at))
            if speed == 0.0 and self.speed == 0.0 and self._pending is None:
                response = SpeedResponse(True, "at rest already" if self.walk.steps else "idle: nothing to stop",
                                         0.0, planned=self.planned())
                event = None
            elif self._pending is not None and self._pending.target == speed:
                future: Future = Future()
                self._pending.waiting.append(future)
                return future
            else:
                superseded = self._pending is not None
                self._drop_pending(f"superseded by a later command ({speed:.2f} m/s)")
                if speed == self.speed:
                    k = self._speed_start()
                    said = f"walking at {speed:.2f} m/s already" if speed else "at rest: the start was dropped"
                    response = SpeedResponse(True, said, speed, k,
                                             self._start_times[k] if k >= 0 else math.nan, self.planned())
                    event = f"command {speed:.2f} m/s: {said}" if superseded else None
                else:
                    future = Future()
                    self._pending = _Pending(speed, self.speed, self.source.route(self.speed, speed), self.clock(),
                                             [future])
                    self._pending.future.add_done_callback(lambda f, p=self._pending: self._route_done(p))
                    self.last_event = f"command {speed:.2f} m/s: solving its steps from {self.speed:.2f} m/s"
                    event, response = self.last_event, None
            if response is not None and event is not None:
                self.last_event = event
        if event is not None:
            self.on_change(event)
        return _done(response) if response is not None else future

    def advance(self, until: float) -> list:
        """Commit steps so that the walk covers stream time ``until`` plus the horizon;
        returns the steps appended. Cheap (no solving): called by the stream."""
        events = []
        with self._lock:
            self.time = max(self.time, float(until))
            n0 = len(self.walk.steps)
            self._check_timeout(events)
            self._fill(until, events)
            appended = self.walk.steps[n0:]
        for event in events:
            self.on_change(event)
        return appended

    # ----------------------------------------------------------------- internals
    def _fill(self, until: float, events: list | None = None) -> None:
        events = [] if events is None else events
        while self.duration < until + self.horizon_s or not self.walk.steps:
            p = self._pending
            if p is not None and p.future.done():
                self._take(p, events)
                continue
            if self.speed == 0.0 or self._cycle is None:
                return  # at rest (or waiting for a start step): nothing to walk
            self._append(self._cycle)

    def _append(self, step: Step) -> None:
        self.walk.append(step)
        self._start_times.append(self._duration)
        self._duration += step.step_time

    def _take(self, p: _Pending, events: list) -> None:
        """The pending route is done: append it (at the walk's end: the next boundary)."""
        self._pending = None
        exc = p.future.exception()
        route = None if exc is not None else p.future.result()
        if route is not None and route.from_speed != self.speed:
            exc = WalkError(f"the route starts at {route.from_speed:.2f} m/s, the walk is at {self.speed:.2f}")
        if exc is None:
            k, start = len(self.walk.steps), self.duration
            trial = Walk(list(self.walk.steps), list(self.walk.junctions))
            try:
                trial.extend(route.steps)
                if route.cycle is not None:
                    trial.append(route.cycle)
            except WalkError as err:
                exc = err
        if exc is not None:
            why = getattr(exc, "reason", "") or type(exc).__name__  # GaitFailure's reason, e.g. infeasible
            reason = f"keeping {self.speed:.2f} m/s: no steps to {p.target:.2f} m/s ({why}: {exc})"
            self.last_event = reason
            events.append(reason)
            self._answer(p.waiting, SpeedResponse(False, reason, p.target, planned=self.planned()))
            return
        for s in route.steps:
            self._append(s)
        if route.cycle is not None:
            self._append(route.cycle)
        self.speed, self._cycle = p.target, route.cycle
        kinds = ", ".join(s.kind for s in route.steps)
        self.last_event = (f"{p.target:.2f} m/s from step {k} at t = {start:.3f} s "
                           f"({kinds}{', then its cycle' if route.cycle is not None else ''})")
        events.append(self.last_event)
        self._answer(p.waiting, SpeedResponse(True, self.last_event, p.target, k, start, self.planned()))

    def _route_done(self, p: _Pending) -> None:
        """A route finished solving. From rest nothing is streamed yet: commit it now."""
        events = []
        with self._lock:
            if self._pending is not p:
                return
            if not self.walk.steps or self.ended:
                if self.ended:
                    events.append("a start after a stop begins a new walk")
                    self.walk, self._start_times, self._duration, self.time = Walk(), [], 0.0, 0.0
                self._take(p, events)
            elif p.future.exception() is None:
                events.append(f"steps to {p.target:.2f} m/s ready; they start at the next step boundary")
                self.last_event = events[-1]
            else:
                self._take(p, events)
        for event in events:
            self.on_change(event)

    def _check_timeout(self, events: list) -> None:
        p = self._pending
        if p is None or p.future.done() or self.solve_timeout_s is None:
            return
        waited = self.clock() - p.started
        if waited > self.solve_timeout_s:
            self._pending = None
            self.source.cancel(p.future)
            reason = (f"keeping {self.speed:.2f} m/s: the steps to {p.target:.2f} m/s were not solved within "
                      f"{self.solve_timeout_s:g} s (solve_timeout_s)")
            self.last_event = reason
            events.append(reason)
            self._answer(p.waiting, SpeedResponse(False, reason, p.target, planned=self.planned()))

    def _drop_pending(self, reason: str) -> None:
        p = self._pending
        if p is None:
            return
        self._pending = None
        self.source.cancel(p.future)
        self._answer(p.waiting, SpeedResponse(False, reason, p.target, planned=self.planned()))

    def _speed_start(self) -> int:
        """Index of the first step of the current speed's run (its route's first step)."""
        k = len(self.walk.steps) - 1
        while k > 0 and self.walk.steps[k - 1].kind == "cycle" and self.walk.steps[k - 1].to_speed == self.speed:
            k -= 1
        while k > 0 and self.walk.steps[k - 1].kind in ("transition", "start"):
            k -= 1
        return k

    @staticmethod
    def _answer(waiting: list, response: SpeedResponse) -> None:
        for f in waiting:
            if not f.done():
                f.set_result(response)

    def _refuse(self, reason: str) -> Future:
        self.last_event = reason
        self.on_change(reason)
        return _done(SpeedResponse(False, reason, planned=self.planned()))
