"""Simulator configuration: the station config's `[sim]` table and fault specs.

Load with `groundstation.core.schema.load(SimConfig, data.get("sim", {}), filename)`; every field
has a default, so `[sim]` may be absent. Faults come from `[[sim.faults]]` tables or at run
time through `SimWorld.inject`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

MAX_FAULT_TIME = 1e6  # s: a fault starts and lasts at most this long (11.6 days), or lasts until the end (inf)
MIN_GUST_DIRECTION = 1e-3  # a gust direction shorter than this has no reliable direction (its norm underflows)
FaultKind = Literal["mocap_dropout", "packet_loss", "link_loss", "motor_failure", "battery_drop", "gust"]
FAULT_KINDS: tuple[str, ...] = ("mocap_dropout", "packet_loss", "link_loss", "motor_failure", "battery_drop", "gust")


@dataclass(frozen=True)
class FaultSpec:
    """One fault on one drone, active for sim time `at <= t < at + duration` (s).

    `magnitude` by kind:
      mocap_dropout  fraction of mocap frames lost (1 = the body vanishes)
      packet_loss    probability that each radio packet (setpoint, extpose) is lost
      link_loss      unused: every packet is lost and the driver reports `connected=False`
      motor_failure  fraction of thrust lost on motor `motor` (1..4, M1 front right; 1 = dead)
      battery_drop   volts taken off the battery voltage (a damaged cell); large drops
                     also cap the motors through the firmware's battery compensation
      gust           wind speed (m/s) along `direction` (world frame); acts through the
                     rotor drag of eq. 6 (C (v_wind - v)), so it needs drag enabled
    """

    kind: FaultKind
    drone: str
    at: float
    duration: float = math.inf
    magnitude: float = 1.0
    motor: int = 1
    direction: tuple[float, float, float] = (1.0, 0.0, 0.0)

    @property
    def end(self) -> float:
        return self.at + self.duration

    def validate(self) -> None:
        if self.kind not in FAULT_KINDS:
            raise ValueError(f"kind: must be one of {', '.join(FAULT_KINDS)}, got {self.kind!r}")
        if not 0 <= self.at <= MAX_FAULT_TIME:
            raise ValueError(f"at: must be a time within 0..{MAX_FAULT_TIME:g} s, got {self.at:g}")
        if not (0 < self.duration <= MAX_FAULT_TIME or self.duration == math.inf):
            raise ValueError(f"duration: must be within (0, {MAX_FAULT_TIME:g}] s, or inf (until the end), "
                             f"got {self.duration:g}")
        if not abs(self.magnitude) <= 30:
            raise ValueError(f"magnitude: must be within -30..30, got {self.magnitude:g}")
        if self.kind in ("mocap_dropout", "packet_loss", "motor_failure") and not 0 <= self.magnitude <= 1:
            raise ValueError(f"magnitude: a {self.kind} magnitude is a fraction in 0..1, got {self.magnitude}")
        if self.kind == "battery_drop" and not 0 <= self.magnitude <= 4.2:
            raise ValueError(f"magnitude: battery_drop takes volts in 0..4.2, got {self.magnitude}")
        if self.kind == "gust" and not abs(self.magnitude) <= 30:
            raise ValueError(f"magnitude: gust speed must be within +-30 m/s, got {self.magnitude}")
        if not 1 <= self.motor <= 4:
            raise ValueError(f"motor: must be 1..4, got {self.motor}")
        if len(self.direction) != 3 or not all(math.isfinite(v) and abs(v) <= 1e3 for v in self.direction):
            raise ValueError(f"direction: needs 3 finite numbers within -1000..1000, got {list(self.direction)}")
        if self.kind == "gust" and not math.hypot(*self.direction) >= MIN_GUST_DIRECTION:
            raise ValueError(f"direction: a gust direction needs a length of at least {MIN_GUST_DIRECTION:g}, "
                             f"got {list(self.direction)}")


@dataclass(frozen=True)
class SimConfig:
    """`[sim]`: physics and mocap rates (Hz), mocap noise (m std), latency (s), dropout
    (probability per frame), extra mass (kg), battery, seed, faults."""

    physics_rate: int = 1000
    mocap_rate: float = 100.0
    mocap_noise: float = 0.0005
    mocap_latency: float = 0.005
    mocap_dropout: float = 0.0
    extra_mass: float = 0.0
    drag: bool = True
    battery_capacity_mah: float = 250.0
    battery_soc: float = 1.0
    crash_speed: float = 1.0
    seed: int = 0
    faults: list[FaultSpec] = field(default_factory=list)

    def validate(self) -> None:
        if not 500 <= self.physics_rate <= 2000:
            raise ValueError(f"physics_rate: must be in 500..2000 Hz, got {self.physics_rate}")
        if not 1 <= self.mocap_rate <= self.physics_rate:
            raise ValueError(f"mocap_rate: must be in 1..physics_rate Hz, got {self.mocap_rate}")
        if not 0 <= self.mocap_noise <= 1:
            raise ValueError(f"mocap_noise: must be in 0..1 m, got {self.mocap_noise}")
        if not 0 <= self.mocap_latency <= 1:
            raise ValueError(f"mocap_latency: must be in 0..1 s, got {self.mocap_latency}")
        if not 0 <= self.mocap_dropout < 1:
            raise ValueError(f"mocap_dropout: a probability per frame in 0..1, got {self.mocap_dropout}")
        if not 0 <= self.extra_mass <= 0.03:
            raise ValueError(f"extra_mass: must be in 0..0.03 kg (a Crazyflie lifts ~15 g more), got {self.extra_mass}")
        if not self.battery_capacity_mah > 0:
            raise ValueError("battery_capacity_mah: must be > 0")
        if not 0 <= self.battery_soc <= 1:
            raise ValueError(f"battery_soc: state of charge in 0..1, got {self.battery_soc}")
        if not self.crash_speed > 0:
            raise ValueError("crash_speed: must be > 0 m/s")
        for i, f in enumerate(self.faults):
            try:
                f.validate()
            except ValueError as exc:
                raise ValueError(f"faults[{i}].{exc}") from None
