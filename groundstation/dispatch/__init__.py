"""Event handling of the group system (report sections I-A, II, V-D, recommendation VIII).

- `Event`, `EventState`, `validate_event`, `EventError`: events and their lifecycle.
- `Dispatcher(grid, speeds, DispatchConfig, coverage=...)`: FCFS dispatch of the m
  closest UAVs (one distance field per event), slots at a safe separation, optional
  busy-but-sooner UAVs, re-coverage when the free set changes; `tick(t, positions,
  available)` returns `GoTo` / `StatusChange` / `Notice` actions.
- `recover(...)`: Hungarian re-coverage with coincident-point separation.
- `poisson_events(...)`: seeded Poisson event stream following the scenario densities.
"""
from groundstation.dispatch.dispatcher import Action, DispatchConfig, Dispatcher, GoTo, Notice, StatusChange
from groundstation.dispatch.events import FINAL, Event, EventError, EventState, validate_event
from groundstation.dispatch.geometry import SeparationConfig, crossings, polylines_cross, spread
from groundstation.dispatch.poisson import poisson_events, sample_positions
from groundstation.dispatch.recoverage import Recoverage, assign, length_matrix, recover, separate

__all__ = ["Action", "DispatchConfig", "Dispatcher", "GoTo", "Notice", "StatusChange", "FINAL", "Event",
           "EventError", "EventState", "validate_event", "SeparationConfig", "crossings", "polylines_cross",
           "spread", "poisson_events", "sample_positions", "Recoverage", "assign", "length_matrix", "recover",
           "separate"]
