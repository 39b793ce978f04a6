"""`groundstation scan`: Crazyradios and the Crazyflies they hear, USB Crazyflies, UDP sims.

Radios and USB go through cflib's own scan; UDP sims are probed with cflib's probe (one
null CRTP packet, 0xFF) on a port range, all ports at once.
"""
from __future__ import annotations

import argparse
import re
import socket
import time

from groundstation.app.cli_args import number
from groundstation.core.errors import UserError

NAME = "scan"
HELP = "list Crazyradios, the Crazyflies they reach, USB Crazyflies and simulated Crazyflies on UDP, with URIs"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--udp-host", default="127.0.0.1", help="host to probe for simulated Crazyflies (default 127.0.0.1)")
    p.add_argument("--udp-ports", default="19850-19859", help="UDP ports to probe: 19850-19859 (cflib's range, default) "
                        "or a list such as 19850,19852")
    p.add_argument("--address", action="append", default=[],
                   help="radio address to scan for besides the default E7E7E7E7E7 (repeatable), e.g. E7E7E7E701")
    p.add_argument("--no-radio", action="store_true", help="skip the Crazyradio and USB scan")
    p.add_argument("--timeout", type=number(0.0, 60.0, "s", open_lo=True), default=0.3,
                   help="UDP probe timeout in seconds (default 0.3)")


def probe_udp(host: str, ports: list[int], timeout: float = 0.3) -> list[str]:
    """URIs of the ports on `host` that answer cflib's null-packet probe within `timeout` s."""
    socks = {}
    try:
        for port in ports:
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.setblocking(False)
            try:
                s.connect((host, port))
                s.send(b"\xff")
            except OSError:
                s.close()
                continue
            socks[port] = s
        found: set[int] = set()
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and len(found) < len(socks):
            for port, s in socks.items():
                if port in found:
                    continue
                try:
                    if s.recv(64):
                        found.add(port)
                except (BlockingIOError, ConnectionRefusedError):
                    pass
            time.sleep(0.005)
        return [f"udp://{host}:{p}" for p in sorted(found)]
    finally:
        for s in socks.values():
            s.close()


def _ports(text: str) -> list[int]:
    """"19850-19859" or "19850,19852,20000-20003" -> sorted distinct ports."""
    ports: set[int] = set()
    for part in text.split(","):
        m = re.match(r"^(\d+)(?:-(\d+))?$", part.strip())
        if not m:
            raise UserError(f"--udp-ports: {text!r} must look like 19850-19859 or 19850,19852")
        lo, hi = int(m.group(1)), int(m.group(2) or m.group(1))
        if not (1 <= lo <= hi <= 65535 and hi - lo < 4096):
            raise UserError(f"--udp-ports: {part!r}: ranges of at most 4096 ports within 1..65535")
        ports.update(range(lo, hi + 1))
    if len(ports) > 4096:
        raise UserError("--udp-ports: at most 4096 ports")
    return sorted(ports)


def scan_radios(addresses: list[str]) -> list[str]:
    """Lines describing each Crazyradio (by serial) and the Crazyflies it hears, plus USB ones."""
    from drivers.crazyflie import init_cflib

    init_cflib()
    lines = []
    try:
        from cflib.drivers.crazyradio import get_serials

        serials = list(get_serials())
    except Exception as exc:  # no libusb / no permission
        return [f"radio: cannot list Crazyradios: {exc} (udev rule installed? see docs/flying-real-crazyflies.md)"]
    if not serials:
        lines.append("radio: no Crazyradio found")
    for k, serial in enumerate(serials):
        lines.append(f"radio://{k}  Crazyradio serial {serial}")
    if serials:
        from cflib.crtp.radiodriver import RadioDriver

        for addr in [None, *addresses]:
            try:
                found = RadioDriver().scan_interface(int(addr, 16) if addr else None)
            except Exception as exc:
                lines.append(f"radio: scan failed: {exc}")
                continue
            lines += [f"  {uri}" for uri, _ in found]
    try:
        from cflib.crtp.usbdriver import UsbDriver

        lines += [f"{uri}  Crazyflie on USB" for uri, _ in UsbDriver().scan_interface(None)]
    except Exception as exc:
        lines.append(f"usb: scan failed: {exc}")
    return lines


def run(args: argparse.Namespace) -> int:
    ports = _ports(args.udp_ports)
    for a in args.address:
        if not re.match(r"^[0-9A-Fa-f]{2,10}$", a):
            raise UserError(f"--address: {a!r} must be up to 10 hex digits, e.g. E7E7E7E701")
    if not args.no_radio:
        for line in scan_radios(args.address):
            print(line)
    uris = probe_udp(args.udp_host, ports, args.timeout)
    print(f"udp: {len(uris)} simulated Crazyflie(s) on {args.udp_host} ({len(ports)} port(s) probed)")
    for uri in uris:
        print(f"  {uri}")
    return 0
