"""Radio link failsafe (reporting): the fleet already marks a silent drone `lost`, sends it
nothing until the link is back, then leaves it idle (old commands dropped). This reports
the loss with what the firmware will do on its own (level after 0.5 s, motors off after 2 s
without setpoints), reassigns the drone's work, reports the outage length on reconnection,
and warns when the link quality stays below `min_quality` for `debounce` s. A drone still
airborne when its link returns (the firmware levels it for up to 2 s) gets a fresh command:
it is landed under control where it is; its old command is never resumed.
"""
from __future__ import annotations

import numpy as np

from ..statemachine import AIRBORNE, State
from .config import LinkConfig
from .hooks import Failsafe, SafetyHooks


class LinkFailsafe(Failsafe):
    kind = "link"

    def __init__(self, fleet, hooks: SafetyHooks, cfg: LinkConfig) -> None:
        super().__init__(fleet, hooks)
        self.cfg = cfg
        self.lost = np.zeros(self.n, dtype=bool)
        self.t_lost = np.zeros(self.n)
        self.was = list(fleet.states)
        self.low_since = np.full(self.n, np.nan)
        self.degraded = np.zeros(self.n, dtype=bool)

    def step(self, fleet) -> None:
        t = fleet.clock.now()
        states = fleet.states
        for i, s in enumerate(states):
            if s == State.LOST and not self.lost[i]:
                self.lost[i] = True
                self.t_lost[i] = t
                self.hooks.mark_unavailable(i, "link_lost")
                flying = self.was[i] in AIRBORNE
                text = ("lost while airborne: the firmware levels out after 0.5 s and stops its motors after 2 s; "
                        "its work is reassigned" if flying else "lost on the ground; its work is reassigned")
                self.fire(i, "link_report", text)
            elif s != State.LOST and self.lost[i]:
                self.lost[i] = False
                self.hooks.mark_available(i, "link_lost")
                est = fleet.estimate
                z = float(est.position[i, 2]) if est is not None and est.valid[i] else 0.0
                if s == State.IDLE and z > self.cfg.airborne_height:
                    # still up (the firmware levelled it): a new command, never the old one -
                    # take control where it is and land it
                    fleet.takeoff(i, max(z, 0.1))
                    fleet.land(i)
                    self.fire(i, "link_restored", f"link back after {t - self.t_lost[i]:.2f} s with the drone still "
                              f"airborne at {z:.2f} m: landing it under control (old commands dropped)", "warning")
                else:
                    self.fire(i, "link_restored", f"link back after {t - self.t_lost[i]:.2f} s; drone idle, "
                              "old commands dropped; it needs a new take-off", "info")
        self.was = list(states)
        q = np.array([t.link_quality for t in self.hooks.telemetry(fleet)], dtype=float)
        low = (q < self.cfg.min_quality) & ~self.lost
        self.low_since[low & np.isnan(self.low_since)] = t
        self.low_since[~low] = np.nan
        for i in np.flatnonzero(low & ~self.degraded & (t - self.low_since >= self.cfg.debounce)):
            self.degraded[i] = True
            self.fire(i, "link_degraded", f"link quality {q[i]:.2f} below {self.cfg.min_quality:g} for {self.cfg.debounce:g} s", "warning")
        recovered = self.degraded & (q >= min(1.0, self.cfg.min_quality + 0.1))
        for i in np.flatnonzero(recovered):
            self.degraded[i] = False
            self.fire(i, "link_quality_ok", f"link quality back to {q[i]:.2f}", "info")
