"""Crazyflie driver over cflib (radio://, usb://, udp:// links), behind `drivers.base.Driver`.

On connect: open the link with cflib's TOC cache (a cached connection fetches no TOC),
set the parameters the mode needs (`stabilizer.estimator`, `stabilizer.controller`,
`kalman.resetEstimation` 1 then 0), start two log blocks (state estimate; battery,
supervisor bits, Kalman variances, RSSI). Commands never block the caller: they go to
a per-drone sender thread that keeps only the newest setpoint and pose and sends them at
most at `RadioConfig.setpoint_hz` / `pose_hz`; stop and notify-stop are queued and never
dropped. The link counts as lost on cflib's `connection_lost` or after `link_timeout`
without log data; the driver then reconnects every `reconnect_interval` s.
"""
from __future__ import annotations

import collections
import logging
import math
import os
import re
import threading
import time
from typing import Callable

import numpy as np

from drivers import units
from drivers.base import DriverError, Pose, Telemetry
from drivers.radio import RadioConfig

log = logging.getLogger(__name__)

# supervisor.info bits (firmware supervisor.h; cflib crazyflie/supervisor.py)
BIT_CAN_BE_ARMED, BIT_IS_ARMED, BIT_AUTO_ARMED = 1 << 0, 1 << 1, 1 << 2
BIT_CAN_FLY, BIT_IS_FLYING, BIT_IS_LOCKED, BIT_IS_CRASHED = 1 << 3, 1 << 4, 1 << 6, 1 << 7
LOC_PORT, LOC_GENERIC_CH, LOC_EMERGENCY_STOP = 6, 1, 3  # crtp_localization_service.h
SUPERVISOR_PROTOCOL = 12  # CRTP protocol with the supervisor port (arming requests)
ARM_RETRY_S = 0.5
WATCHDOG_LEVEL_S, WATCHDOG_CUT_S = 0.5, 2.0  # firmware setpoint watchdog (supervisor)
BURST = 2  # rate limiter depth: after a scheduling stall up to 2 late packets go back to back
CONNECT_TIMEOUT_S = 20.0  # an uncached table download takes seconds; cached, a fraction of one
RESET_WAIT_S = 0.1  # cflib utils/reset_estimator.py: kalman.resetEstimation 1, 0.1 s, then 0

STATE_VARS = ["stateEstimate.x", "stateEstimate.y", "stateEstimate.z",
              "stateEstimate.vx", "stateEstimate.vy", "stateEstimate.vz"]
STATUS_VARS = ["pm.vbat", "supervisor.info", "kalman.varPX", "kalman.varPY", "kalman.varPZ",
               "stateEstimate.yaw", "radio.rssi"]


def close_cf(cf) -> None:
    """Close a cflib link; its latency-ping thread is stopped first (if it is left running,
    it can hit the closed socket and cflib's error path then tries to join itself)."""
    try:
        cf.link_statistics.stop()
    except Exception:
        pass
    try:
        cf.close_link()
    except Exception as exc:
        log.debug("close_link: %s", exc)


UDEV_HINT = ("on Linux give your user the Crazyradio with the udev rule of README.md 'Radio setup' "
             "(/etc/udev/rules.d/99-bitcraze.rules, group plugdev) and re-plug it")


def link_failure(name: str, uri: str, message: str, timeout: float) -> tuple[str, bool]:
    """cflib's reason for a failed connection (often a whole traceback) as one actionable line,
    `<name>: cannot connect to <uri>: <what to do>`, and whether trying again within the connect
    timeout can help (a lost packet on a udp:// link can; a missing, busy or inaccessible
    Crazyradio cannot)."""
    text = " ".join(message.split())
    dongle = uri.split("/")[2] if uri.startswith("radio://") and uri.count("/") >= 2 else ""
    head = f"{name}: cannot connect to {uri}"
    if re.search(r"Cannot find a Crazyradio Dongle|No Crazyradio", text, re.I):
        return f"{head}: no Crazyradio found: plug one in; {UDEV_HINT}", False
    if re.search(r"Cannot find radio with serial|Cannot find Crazyradio ", text):
        return f"{head}: no Crazyradio with serial {dongle} is plugged in (`groundstation scan` lists them)", False
    if re.search(r"Errno 13|Access denied|insufficient permissions|LIBUSB_ERROR_ACCESS", text, re.I):
        return f"{head}: no permission to open the Crazyradio: {UDEV_HINT}", False
    if re.search(r"Errno 16|Resource busy|LIBUSB_ERROR_BUSY", text, re.I):
        return (f"{head}: the Crazyradio is busy: another program (cfclient, a second station, a scan) has it "
                "open; close it and start again"), False
    if re.search(r"No backend available|NoBackendError", text, re.I):
        return f"{head}: cannot use USB: libusb is missing (install libusb-1.0)", False
    if re.search(r"No driver found or malformed URI|WrongUriType", text, re.I):
        return f"{head}: not a link URI cflib can open (e.g. radio://0/80/2M/E7E7E7E701)", False
    if not text or re.search(r"Too many packets lost|No answer|not answering|timed out|Connection refused", text, re.I):
        where = ("is it switched on, on the URI's channel, data rate and address, and in range?" if dongle else
                 "is the (simulated) Crazyflie running at that address?")
        return f"{head}: no answer from the Crazyflie within {timeout:.1f} s: {where}", True
    first = message.strip().splitlines()[0]
    return f"{head}: {first[:160]}", True


class _OneLine(logging.Filter):
    """cflib logs a whole traceback for every failed link attempt (and keeps logging while a link
    dies): keep the first line of each record and drop a repeat of the same line within `quiet_s`."""

    def __init__(self, quiet_s: float = 10.0) -> None:
        super().__init__()
        self.quiet_s = quiet_s
        self._last: dict[str, float] = {}
        self._lock = threading.Lock()

    def filter(self, record: logging.LogRecord) -> bool:
        if record.name.split(".")[0] not in TAMED_LOGGERS:
            return True
        try:
            text = record.getMessage()
        except Exception:  # a malformed library log call must not break logging
            text = str(record.msg)
        first = (text.strip().splitlines() or [""])[0][:200]
        now = time.monotonic()
        with self._lock:
            if now - self._last.get(first, -math.inf) < self.quiet_s:
                return False
            if len(self._last) > 256:
                self._last.clear()
            self._last[first] = now
        record.msg, record.args, record.exc_info, record.exc_text, record.stack_info = first, (), None, None, None
        return True


TAMED_LOGGERS = ("cflib", "usb")
_ONE_LINE = _OneLine()


def tame_cflib_logging() -> None:
    """cflib's (and pyusb's) log records: silent unless the root logger shows debug output (-vv),
    and then one line each, a repeat at most every 10 s. The filter sits on every root handler
    (records of cflib's submodules reach those without passing a filter of the "cflib" logger)
    and on the "cflib" logger itself; idempotent."""
    for h in logging.getLogger().handlers:
        if _ONE_LINE not in h.filters:
            h.addFilter(_ONE_LINE)
    debug = logging.getLogger().getEffectiveLevel() <= logging.DEBUG
    for name in TAMED_LOGGERS:
        lg = logging.getLogger(name)
        if _ONE_LINE not in lg.filters:
            lg.addFilter(_ONE_LINE)
        if not debug and lg.level == logging.NOTSET:  # the driver reports what matters in its own words
            lg.setLevel(logging.CRITICAL)


def init_cflib() -> None:
    """Register cflib's link drivers once (cflib keeps them in a module list); tame its logging."""
    import cflib.crtp

    tame_cflib_logging()
    if not cflib.crtp.CLASSES:
        cflib.crtp.init_drivers()


def onboard_state(info: int, since_setpoint: float, was_flying: bool, stopped: bool = False) -> str:
    """Telemetry.onboard_state from supervisor.info bits, the time since our last setpoint,
    whether it was flying, and whether we stopped it on purpose since the last setpoint."""
    if info & BIT_IS_CRASHED:
        return "crashed"
    if stopped:  # our stop: motors off (the supervisor reports "flying" for 2 s more, its hysteresis)
        return "locked"
    if info & BIT_IS_LOCKED:
        return "watchdog_cut" if was_flying and not stopped and since_setpoint > WATCHDOG_LEVEL_S else "locked"
    if info & BIT_IS_FLYING:
        return "watchdog_level" if since_setpoint > WATCHDOG_LEVEL_S else "flying"
    return "ready" if info & BIT_CAN_FLY else "locked"


def _send_emergency_stop(cf) -> None:
    """The localization port's emergency-stop packet (crtp_localization_service.c): the
    supervisor locks the motors until a reboot, whatever setpoints follow. Sent as a raw
    packet, which every firmware with a supervisor understands."""
    from cflib.crtp.crtpstack import CRTPPacket

    pk = CRTPPacket()
    pk.port, pk.channel = LOC_PORT, LOC_GENERIC_CH
    pk.data = bytes((LOC_EMERGENCY_STOP,))
    cf.send_packet(pk)


class _LinkFailure(DriverError):
    """A connection failure that trying again cannot mend (no Crazyradio, no permission, busy, bad URI)."""


class _Sender(threading.Thread):
    """Newest-value mailbox between the caller and cflib: the caller never waits for the radio."""

    def __init__(self, name: str, setpoint_hz: float, pose_hz: float) -> None:
        super().__init__(name=f"cf-send-{name}", daemon=True)
        self._cond = threading.Condition()
        self._urgent: collections.deque = collections.deque()
        self._setpoint: tuple | None = None
        self._pose: tuple | None = None
        self._sp_dt, self._pose_dt = 1.0 / setpoint_hz, 1.0 / pose_hz
        self._next_sp = self._next_pose = 0.0
        self._closed = False
        self.cf = None
        self.sent: collections.Counter[str] = collections.Counter()  # commands sent, by cflib function

    def urgent(self, fn: str, *args) -> None:
        with self._cond:
            self._urgent.append((fn, args))
            self._cond.notify()

    def setpoint(self, fn: str, *args) -> None:
        with self._cond:
            self._setpoint = (fn, args)
            self._cond.notify()

    def pose(self, *args) -> None:
        with self._cond:
            self._pose = ("extpose", args)
            self._cond.notify()

    def clear(self) -> None:
        with self._cond:
            self._setpoint = None

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify()

    def _take(self) -> list[tuple]:
        now = time.monotonic()
        out = list(self._urgent)
        self._urgent.clear()
        if self._setpoint is not None and now >= self._next_sp:
            out.append(self._setpoint)
            self._setpoint, self._next_sp = None, max(self._next_sp + self._sp_dt, now - BURST * self._sp_dt)
        if self._pose is not None and now >= self._next_pose:
            out.append(self._pose)
            self._pose, self._next_pose = None, max(self._next_pose + self._pose_dt, now - BURST * self._pose_dt)
        return out

    def _wait_s(self) -> float | None:
        now = time.monotonic()
        due = [t for t, slot in ((self._next_sp, self._setpoint), (self._next_pose, self._pose)) if slot is not None]
        return max(0.0, min(due) - now) if due else None

    def run(self) -> None:
        while True:
            with self._cond:
                while not self._closed:
                    batch = self._take()
                    if batch:
                        break
                    self._cond.wait(self._wait_s())
                if self._closed:
                    return
            cf = self.cf
            for fn, args in batch:
                if cf is None or cf.link is None:
                    continue
                try:
                    if fn == "extpose":
                        cf.extpos.send_extpose(*args)
                    elif fn == "emergency_stop":
                        _send_emergency_stop(cf)
                    elif fn == "arm":
                        cf.supervisor.send_arming_request(True)
                    else:
                        getattr(cf.commander, fn)(*args)
                    self.sent[fn] += 1
                except Exception as exc:  # a dying link must not kill the sender
                    log.debug("send %s failed: %s", fn, exc)


class CrazyflieDriver:
    """One Crazyflie over cflib. Units in and out are SI (see `drivers.units` for the wire)."""

    def __init__(self, name: str, uri: str, radio: RadioConfig | None = None,
                 pose_sink=None, clock: Callable[[], float] = time.monotonic) -> None:
        self.name = name
        self.uri = uri
        self.cfg = radio or RadioConfig()
        self.pose_sink = pose_sink  # a drivers.radio.PoseBroadcaster when poses go packed
        self._clock = clock
        self._lock = threading.Lock()
        self._cf = None
        self._sender = _Sender(name, self.cfg.setpoint_hz, self.cfg.pose_hz)
        self._sender.start()
        self._connected = False
        self._lost_reason = ""
        self._closing = threading.Event()
        self._monitor: threading.Thread | None = None
        self._connect_timeout = CONNECT_TIMEOUT_S
        self._unlocked = False
        self._last_setpoint = -math.inf
        self._last_stop = -math.inf
        self._last_arm = -math.inf
        self._protocol = 0
        self._was_flying = False
        self._last_log = self._connected_at = -math.inf
        self._log_times: collections.deque = collections.deque(maxlen=256)
        self._radio_quality: float | None = None
        self.connect_time = math.nan  # s, the last successful connection
        self.connects = 0
        self.values: dict[str, float] = {"pm.vbat": math.nan, "supervisor.info": 0.0}

    # ---- connection -------------------------------------------------------------------
    def connect(self, timeout: float = CONNECT_TIMEOUT_S) -> None:
        """Open the link within `timeout` s. The first connection to a firmware build downloads
        its whole parameter and log tables (about 1000 entries and 150 persistence queries, a few
        seconds over a radio): one attempt gets the whole budget, so a slow table download is
        never cut off and restarted; a failed attempt is retried while time remains."""
        self._connect_timeout = timeout
        t0 = self._clock()
        deadline = time.monotonic() + timeout
        while True:
            remaining = deadline - time.monotonic()
            try:
                self._open(remaining)
                break
            except _LinkFailure as exc:  # nothing a retry can mend (no radio, busy, bad URI): say so now
                raise DriverError(str(exc)) from None
            except DriverError:
                if deadline - time.monotonic() < 0.5:
                    raise
                time.sleep(0.2)  # a failed attempt returns at once on some links: never spin
        self.connect_time = self._clock() - t0
        log.info("%s: connected to %s in %.3f s", self.name, self.uri, self.connect_time)
        if self._monitor is None:
            self._monitor = threading.Thread(target=self._watch, name=f"cf-watch-{self.name}", daemon=True)
            self._monitor.start()

    def _open(self, timeout: float) -> None:
        init_cflib()
        from cflib.crazyflie import Crazyflie

        cache = os.path.expanduser(self.cfg.toc_cache) if self.cfg.toc_cache else None
        cf = Crazyflie(rw_cache=cache)
        done = threading.Event()
        failed: list[str] = []

        def on_failed(uri: str, msg: str) -> None:
            failed.append(msg)
            done.set()

        cf.fully_connected.add_callback(lambda uri: done.set())
        cf.connection_failed.add_callback(on_failed)
        cf.connection_lost.add_callback(lambda uri, msg, cf=cf: self._on_lost(cf, msg))
        cf.link_statistics.link_quality_updated.add_callback(self._on_radio_quality)
        cf.open_link(self.uri)
        if not done.wait(timeout) or failed:
            close_cf(cf)
            why, retry = link_failure(self.name, self.uri, failed[0] if failed else "", timeout)
            raise DriverError(why) if retry else _LinkFailure(why)
        try:
            self._setup(cf, max(1.0, timeout))
        except Exception as exc:
            close_cf(cf)
            raise DriverError(f"{self.name}: {self.uri}: setup failed: {exc}") from None
        with self._lock:
            self._cf = cf
            self._sender.cf = cf
            self._protocol = int(cf.platform.get_protocol_version())
            self._connected, self._lost_reason = True, ""
            self._last_log = self._connected_at = self._clock()
            self._log_times.clear()
            self._unlocked = False
            self.connects += 1

    def _setup(self, cf, timeout: float) -> None:
        wanted: list[tuple[str, float]] = [("stabilizer.estimator", self.cfg.estimator),
                                           ("stabilizer.controller", self.cfg.controller)]
        if self.cfg.ext_pos_std > 0:
            wanted.append(("locSrv.extPosStdDev", self.cfg.ext_pos_std))
        for name, value in wanted:
            cf.param.set_value(name, value)
        # Kalman reset as cflib's reset_estimator does it: 1, wait 0.1 s, then 0
        cf.param.set_value("kalman.resetEstimation", 1)
        time.sleep(RESET_WAIT_S)
        cf.param.set_value("kalman.resetEstimation", 0)
        wanted.append(("kalman.resetEstimation", 0))
        deadline = time.monotonic() + timeout
        for name, value in wanted:
            group, var = name.split(".")
            while True:
                got = cf.param.values.get(group, {}).get(var)
                if got is not None and math.isclose(float(got), float(value), rel_tol=1e-5, abs_tol=1e-9):
                    break
                if time.monotonic() > deadline:
                    raise DriverError(f"parameter {name} did not take the value {value} (reads {got})")
                time.sleep(0.005)
        from cflib.crazyflie.log import LogConfig

        for block_name, names in (("gs_state", STATE_VARS), ("gs_status", STATUS_VARS)):
            lc = LogConfig(block_name, self.cfg.log_period_ms)
            for n in names:
                if cf.log.toc.get_element_by_complete_name(n) is not None:
                    lc.add_variable(n)
            cf.log.add_config(lc)
            lc.data_received_cb.add_callback(self._on_log)
            lc.start()

    def _on_lost(self, cf, msg: str) -> None:
        with self._lock:
            if self._connected and cf is self._cf:
                self._connected = False
                self._lost_reason = msg.splitlines()[0] if msg else "link error"
                log.warning("%s: link lost: %s", self.name, self._lost_reason)

    def _on_radio_quality(self, q: float) -> None:
        self._radio_quality = float(q) / 100.0

    def _on_log(self, timestamp: int, data: dict, logconf) -> None:
        now = self._clock()
        with self._lock:
            self.values.update(data)
            self._last_log = now
            self._log_times.append(now)
            if int(self.values.get("supervisor.info", 0)) & BIT_IS_FLYING:
                self._was_flying = True
            elif int(self.values.get("supervisor.info", 0)) & BIT_CAN_FLY:
                self._was_flying = False

    def _watch(self) -> None:
        """Declare the link lost after `link_timeout` without log data; reconnect."""
        next_try = 0.0
        prev = self._clock()
        grace_until = -math.inf
        while not self._closing.wait(0.02):
            now = self._clock()
            if now - prev > 0.1:  # this whole process was stalled (CPU starved), not the link:
                grace_until = now + 0.1  # let the queued log packets be read before judging
            prev = now
            with self._lock:
                if self._connected and now > grace_until and now - self._last_log > self.cfg.link_timeout:
                    self._connected = False
                    self._lost_reason = f"no log data for {now - self._last_log:.2f} s"
                    log.warning("%s: link lost: %s", self.name, self._lost_reason)
                lost, cf = not self._connected, self._cf
            if not lost:
                continue
            if cf is not None:
                with self._lock:
                    self._cf, self._sender.cf = None, None
                close_cf(cf)
                next_try = now + self.cfg.reconnect_interval
            if self.cfg.reconnect_interval > 0 and now >= next_try and not self._closing.is_set():
                try:
                    self._open(self._connect_timeout)
                    log.warning("%s: link back (%s)", self.name, self.uri)
                except DriverError as exc:
                    log.info("%s: reconnect failed: %s", self.name, exc)
                next_try = self._clock() + self.cfg.reconnect_interval

    def disconnect(self) -> None:
        if self.telemetry().onboard_state in ("flying", "watchdog_level"):
            self.stop()
            time.sleep(0.05)
        self._closing.set()
        if self._monitor is not None:
            self._monitor.join(timeout=2.0)
        self._sender.close()
        with self._lock:
            cf, self._cf, self._sender.cf, self._connected = self._cf, None, None, False
        if cf is not None:
            close_cf(cf)
        if self.pose_sink is not None:
            self.pose_sink.release(self.name)

    # ---- commands (never block) -------------------------------------------------------
    def _stream(self, fn: str, *args) -> None:
        now = self._last_setpoint = self._clock()
        self._arm_if_needed(now)
        self._sender.setpoint(fn, *args)

    def _arm_if_needed(self, now: float) -> None:
        """A platform that needs arming (Crazyflie 2.1 Brushless: no AUTO_ARMED bit) and can
        be armed gets an arming request before its setpoints (supervisor.c disarms it again
        after landing)."""
        info = int(self.values.get("supervisor.info", 0))
        if info & BIT_AUTO_ARMED or info & BIT_IS_ARMED or not info & BIT_CAN_BE_ARMED:
            return
        if now - self._last_arm < ARM_RETRY_S or self._protocol < SUPERVISOR_PROTOCOL:
            return
        self._last_arm = now
        self._sender.urgent("arm")

    def send_attitude(self, roll: float, pitch: float, yaw_rate: float, thrust: float) -> None:
        if not self._unlocked or self._clock() - self._last_setpoint > WATCHDOG_LEVEL_S:
            self._sender.urgent("send_setpoint", 0.0, 0.0, 0.0, 0)  # thrust lock: zero setpoint first
            self._unlocked = True
        self._stream("send_setpoint", *units.attitude_to_cflib(roll, pitch, yaw_rate, thrust))

    def send_velocity(self, velocity: np.ndarray, yaw_rate: float) -> None:
        vx, vy, vz = (float(v) for v in velocity)
        self._stream("send_velocity_world_setpoint", vx, vy, vz, units.yaw_rate_to_cflib_world(yaw_rate))

    def send_position(self, position: np.ndarray, yaw: float) -> None:
        x, y, z = (float(v) for v in position)
        self._stream("send_position_setpoint", x, y, z, units.yaw_to_cflib(yaw))

    def send_external_pose(self, pose: Pose) -> None:
        if self.pose_sink is not None:
            self.pose_sink.submit(self.name, pose)
            return
        x, y, z = (float(v) for v in pose.position)
        qx, qy, qz, qw = (float(v) for v in pose.quaternion)
        self._sender.pose(x, y, z, qx, qy, qz, qw)

    def notify_setpoint_stop(self) -> None:
        self._last_stop = self._clock()
        self._sender.clear()
        self._unlocked = False
        self._sender.urgent("send_notify_setpoint_stop")

    def stop(self) -> None:
        self._last_stop = self._clock()
        self._sender.clear()
        self._unlocked = False
        self._sender.urgent("send_stop_setpoint")

    def emergency_stop(self) -> None:
        """Latched emergency stop: the localization emergency-stop packet, which locks the
        firmware (a stop setpoint alone does not: the next setpoint restarts the motors), then
        stop setpoints in case the packet is lost. Recovery needs a reboot of the drone."""
        self._last_stop = self._clock()
        self._sender.clear()
        self._unlocked = False
        self._sender.urgent("emergency_stop")
        self._sender.urgent("send_stop_setpoint")
        self._sender.urgent("emergency_stop")
        self._sender.urgent("send_stop_setpoint")

    # ---- telemetry --------------------------------------------------------------------
    def telemetry(self) -> Telemetry:
        now = self._clock()
        with self._lock:
            v = dict(self.values)
            recent = sum(1 for t in self._log_times if now - t <= 1.0)
            connected, last = self._connected, self._last_log
        window = min(1.0, now - self._connected_at)  # log packets expected since connecting, at most 1 s
        expected = 2 * 1000.0 / self.cfg.log_period_ms * window
        quality = min(1.0, recent / expected) if connected and expected >= 2 else float(connected)
        if self._radio_quality is not None and connected:
            quality = min(quality, self._radio_quality)
        state = onboard_state(int(v.get("supervisor.info", 0)), now - self._last_setpoint, self._was_flying,
                              self._last_stop >= self._last_setpoint)
        return Telemetry(t=last if math.isfinite(last) else now, battery_v=float(v.get("pm.vbat", math.nan)),
                         link_quality=quality, onboard_state=state,
                         connected=connected)

    @property
    def lost_reason(self) -> str:
        return self._lost_reason

    def estimate(self) -> dict[str, np.ndarray | float]:
        """The onboard state estimate: position (m), velocity (m/s), yaw (rad), Kalman variances (m^2)."""
        with self._lock:
            v = dict(self.values)
        g = lambda n: float(v.get(n, math.nan))  # noqa: E731
        return {"position": np.array([g("stateEstimate.x"), g("stateEstimate.y"), g("stateEstimate.z")]),
                "velocity": np.array([g("stateEstimate.vx"), g("stateEstimate.vy"), g("stateEstimate.vz")]),
                "yaw": math.radians(g("stateEstimate.yaw")),
                "variance": np.array([g("kalman.varPX"), g("kalman.varPY"), g("kalman.varPZ")])}

    def estimator_converged(self, threshold: float = 1e-3) -> bool:
        var = self.estimate()["variance"]
        return bool(np.all(np.isfinite(var)) and np.all(var < threshold))


class PoseForwarder(threading.Thread):
    """Stream mocap poses to the Crazyflies' estimators (extpose, or packed via the drivers'
    pose sinks) at `rate` Hz, each new pose once; stops when every driver has disconnected."""

    def __init__(self, poses, drivers: dict[str, "CrazyflieDriver"], bodies: dict[str, str], rate: float) -> None:
        super().__init__(name="extpose-forwarder", daemon=True)
        self.poses, self.drivers, self.bodies, self.dt = poses, drivers, bodies, 1.0 / rate
        self._last: dict[str, float] = {}
        self.forwarded = 0

    def run(self) -> None:
        nxt = time.monotonic()
        while not all(d._closing.is_set() for d in self.drivers.values()):
            nxt += self.dt
            time.sleep(max(0.0, nxt - time.monotonic()))
            try:
                latest = self.poses.latest()
            except Exception as exc:  # mocap gone: the drones' own estimators notice the silence
                log.warning("extpose forwarder: mocap read failed: %s", exc)
                continue
            for name, d in self.drivers.items():
                pose = latest.get(self.bodies.get(name, name))
                if pose is not None and pose.t > self._last.get(name, -math.inf) and d.telemetry().connected:
                    self._last[name] = pose.t
                    d.send_external_pose(pose)
                    self.forwarded += 1


def preflight_problems(telemetry: dict[str, Telemetry], poses: dict[str, Pose], bodies: dict[str, str],
                       converged: dict[str, bool], now: float, min_battery_v: float = 3.8,
                       min_link_quality: float = 0.8, max_pose_age: float = 0.2) -> list[str]:
    """The pre-flight checklist: one line per problem (empty list: clear to take off).

    Per drone: link up and quality >= `min_link_quality`; battery >= `min_battery_v` (a
    resting 1S LiPo under 3.8 V has too little left for a flight); its mocap body seen
    within `max_pose_age` s; onboard estimator converged (Kalman variances small) and
    the drone not locked or crashed.
    """
    problems = []
    for name, tel in telemetry.items():
        body = bodies.get(name, name)
        if not tel.connected:
            problems.append(f"{name}: no radio link")
            continue
        if tel.link_quality < min_link_quality:
            problems.append(f"{name}: link quality {tel.link_quality:.0%} < {min_link_quality:.0%}")
        if not tel.battery_v >= min_battery_v:
            problems.append(f"{name}: battery {tel.battery_v:.2f} V < {min_battery_v:.2f} V")
        pose = poses.get(body)
        if pose is None:
            problems.append(f"{name}: mocap body {body!r} not tracked")
        elif now - pose.t > max_pose_age:
            problems.append(f"{name}: mocap body {body!r} last seen {now - pose.t:.2f} s ago")
        if not converged.get(name, False):
            problems.append(f"{name}: estimator not converged (no external poses reaching it?)")
        if tel.onboard_state in ("crashed", "watchdog_cut", "motor_fault"):
            problems.append(f"{name}: onboard state {tel.onboard_state}: reboot the Crazyflie")
    return problems
