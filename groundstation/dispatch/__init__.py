"""Event handling of the group system (report sections I-A, II, V-D, recommendation VIII).

- `Event`, `EventState`, `validate_event`, `EventError`: events and their lifecycle.
- `Dispatcher(grid, speeds, DispatchConfig, coverage=...)`: dispatch of the m closest
  UAVs (one distance field per event) under `DispatchConfig.policy` "fcfs", "overtake" or
  "sequential", slots at a safe separation, optional busy-but-sooner UAVs, re-coverage when
  the free set changes; `tick(t, positions, available)` returns `GoTo` / `StatusChange` /
  `Notice` actions.
- `plan_queue(...)`, `Plan`: the sequential policy's plan of the queue (sequential.py).
- `recover(...)`: Hungarian re-coverage with coincident-point separation.
- `poisson_events(...)` / `poisson_stream(...)`: seeded Poisson event stream following the scenario densities
  (the stream draws once and makes each `Event` when asked).
"""
from groundstation.dispatch.dispatcher import Action, DispatchConfig, Dispatcher, GoTo, Notice, StatusChange
from groundstation.dispatch.events import FINAL, Event, EventError, EventState, validate_event
from groundstation.dispatch.geometry import SeparationConfig, crossings, polylines_cross, spread
from groundstation.dispatch.poisson import EventStream, poisson_events, poisson_stream, sample_positions
from groundstation.dispatch.recoverage import FieldCache, Recoverage, assign, length_matrix, recover, separate
from groundstation.dispatch.sequential import Plan, plan_queue

__all__ = ["Action", "DispatchConfig", "Dispatcher", "GoTo", "Notice", "StatusChange", "FINAL", "Event",
           "EventError", "EventState", "validate_event", "SeparationConfig", "crossings", "polylines_cross",
           "spread", "poisson_events", "poisson_stream", "EventStream", "sample_positions", "FieldCache",
           "Recoverage", "assign", "length_matrix", "recover", "separate", "Plan", "plan_queue"]
