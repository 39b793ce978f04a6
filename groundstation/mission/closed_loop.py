"""A small lockstep closed loop for the individual system's tests and CLI commands.

clock.sleep_until(t) -> mocap.latest() -> FleetEstimator.update -> FleetController.step ->
driver.send_attitude (or send_velocity in `onboard` mode). With a `SimClock` the simulator
advances in the sleep, so a run is deterministic and as fast as the CPU allows. The full
ground station's fleet loop (groundstation/fleet.py) does the same with state machines and
the bus; this one only flies scripted targets and records a `Trace`.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from groundstation.control.controller import AttitudeCommand, FleetController
from groundstation.control.estimator import Estimate, FleetEstimator, yaw_from_quaternion


@dataclass
class Trace:
    """What happened, sampled every tick: arrays (ticks, drones, ...)."""

    names: list[str]
    t: list[float] = field(default_factory=list)
    position: list[np.ndarray] = field(default_factory=list)  # mocap (NaN if none), (n, 3)
    estimate: list[np.ndarray] = field(default_factory=list)  # (n, 3)
    cross_track: list[np.ndarray] = field(default_factory=list)  # controller's error (n,)
    avoiding: list[np.ndarray] = field(default_factory=list)
    done: list[np.ndarray] = field(default_factory=list)

    def arrays(self) -> dict[str, np.ndarray]:
        return {"t": np.asarray(self.t), "position": np.asarray(self.position), "estimate": np.asarray(self.estimate),
                "cross_track": np.asarray(self.cross_track), "avoiding": np.asarray(self.avoiding),
                "done": np.asarray(self.done)}


class Loop:
    """Lockstep loop over `drivers` (name -> Driver) and one `mocap` PoseSource."""

    def __init__(self, clock, drivers: dict, mocap, controller: FleetController, estimator: FleetEstimator,
                 rate: float = 100.0, mode: str | None = None):
        self.clock, self.drivers, self.mocap = clock, drivers, mocap
        self.names = list(estimator.names)
        self.ctl, self.est = controller, estimator
        self.dt = 1.0 / rate
        self.mode = mode or controller.cfg.mode
        self.active = np.ones(len(self.names), dtype=bool)
        self._last_pose_t = np.full(len(self.names), -np.inf)
        self.trace = Trace(self.names)
        self.t = clock.now()
        self.last: Estimate | None = None

    def connect(self, timeout: float = 5.0) -> None:
        for name in self.names:
            drv = self.drivers[name]
            if hasattr(drv, "connect") and not getattr(drv, "connected", False):
                drv.connect(timeout)

    def unlock(self) -> None:
        """The firmware's thrust lock: one zero setpoint first."""
        for name in self.names:
            self.drivers[name].send_attitude(0.0, 0.0, 0.0, 0.0)

    def poses(self) -> tuple[np.ndarray, np.ndarray]:
        """New mocap positions (n, 3) (NaN rows: nothing new since last tick) and yaws (n,)."""
        latest = self.mocap.latest()
        z = np.full((len(self.names), 3), np.nan)
        yaw = np.full(len(self.names), np.nan)
        for i, name in enumerate(self.names):
            pose = latest.get(name)
            if pose is not None and pose.t > self._last_pose_t[i]:
                self._last_pose_t[i] = pose.t
                z[i] = pose.position
                yaw[i] = yaw_from_quaternion(np.asarray(pose.quaternion, dtype=float))
                if self.mode == "onboard":  # the onboard controller needs mocap fed to it
                    self.drivers[name].send_external_pose(pose)
        return z, yaw

    def tick(self) -> tuple[Estimate, AttitudeCommand]:
        self.t += self.dt
        self.clock.sleep_until(self.t)
        z, yaw = self.poses()
        est = self.est.update(self.t, z, yaw)
        cmd = self.ctl.step(self.dt, est, self.active)
        for i, name in enumerate(self.names):
            drv = self.drivers[name]
            if self.mode == "onboard" and self.ctl.kind[i] != 0:
                drv.send_velocity(cmd.velocity_setpoint[i], float(cmd.yaw_rate[i]))
            else:
                drv.send_attitude(float(cmd.roll[i]), float(cmd.pitch[i]), float(cmd.yaw_rate[i]),
                                  float(cmd.thrust[i]))
        tr = self.trace
        tr.t.append(self.t)
        tr.position.append(z)
        tr.estimate.append(est.position.copy())
        tr.cross_track.append(cmd.cross_track_error.copy())
        tr.avoiding.append(cmd.avoiding.copy())
        tr.done.append(self.ctl.path_done().copy())
        self.last = est
        return est, cmd

    def run_until(self, stop: Callable[[Estimate], bool], timeout: float) -> bool:
        """Tick until `stop(estimate)` or `timeout` s of sim time; True if stopped by `stop`."""
        t_end = self.t + timeout
        while self.t < t_end - 1e-9:
            est, _ = self.tick()
            if stop(est):
                return True
        return False

    def takeoff(self, targets: np.ndarray, yaw: float = 0.0, tol: float = 0.01, timeout: float = 10.0,
                settle: float = 1.0) -> bool:
        """Unlock, hold each drone at `targets` (n, 3), wait until all are within `tol`, then `settle` s."""
        self.connect()
        self.unlock()
        self.tick()
        for i in range(len(self.names)):
            self.ctl.set_hold(i, targets[i], yaw)
        ok = self.run_until(lambda e: bool(np.all(np.linalg.norm(e.position - targets, axis=1) < tol)), timeout)
        self.run_until(lambda e: False, settle)
        return ok

    def fly_until_done(self, timeout: float) -> float:
        """Tick until every drone's path is done; returns the elapsed sim time (inf on timeout)."""
        t0 = self.t
        ok = self.run_until(lambda e: bool(np.all(self.ctl.path_done())), timeout)
        return self.t - t0 if ok else np.inf
