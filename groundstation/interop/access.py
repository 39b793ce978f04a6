"""Bus access control: Zenoh TLS + user/password authentication + access-control rules.

Only the station may publish telemetry and setpoints and serve commands; authenticated
operators may send commands (drone and fleet `cmd`, `events/new`) and read everything;
viewers may only read; anyone else cannot even open a session with the router. The rules
are enforced by a Zenoh router (`groundstation router --config router.toml`, or `zenohd -c
router.json5`); stations and consoles connect to it as clients and listen on nothing, so
the router is the only way in. See docs/access-control.md.

    python -m groundstation.interop.access init DIR --host 192.0.2.10 --operator alice --viewer lab
writes DIR/{ca.pem, ca-key.pem, router.pem, router-key.pem, credentials.txt, router.toml,
router.json5, station-bus.toml, operator-alice.toml, viewer-lab.toml}.
"""
from __future__ import annotations

import argparse
import json
import os
import secrets
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

from groundstation.core.errors import UserError

READ_IN = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"]
READ_OUT = ["put", "delete", "liveliness_token"]
ALL_MESSAGES = ["put", "delete", "declare_subscriber", "query", "declare_queryable", "reply",
                "liveliness_token", "declare_liveliness_subscriber", "liveliness_query"]


def command_keys(prefix: str) -> list[str]:
    """The key expressions of every command queryable (drone, fleet, events)."""
    return [f"{prefix}/drone/*/cmd", f"{prefix}/fleet/cmd", f"{prefix}/events/new"]


def acl_config(prefix: str, stations: list[str], operators: list[str], viewers: list[str]) -> dict:
    """Zenoh `access_control` block (deny by default) for the three roles, by username.

    Ingress = from the client into the router, egress = from the router to the client.
    """
    every = [f"{prefix}/**"]
    cmds = command_keys(prefix)
    rules = [
        {"id": "station_all", "permission": "allow", "flows": ["ingress", "egress"], "messages": ALL_MESSAGES,
         "key_exprs": every},
        {"id": "read_declare", "permission": "allow", "flows": ["ingress"], "messages": READ_IN, "key_exprs": every},
        {"id": "read_data", "permission": "allow", "flows": ["egress"], "messages": READ_OUT, "key_exprs": every},
        {"id": "command_query", "permission": "allow", "flows": ["ingress"], "messages": ["query"], "key_exprs": cmds},
        {"id": "command_reply", "permission": "allow", "flows": ["egress"], "messages": ["reply"], "key_exprs": cmds},
    ]
    subjects, policies = [], []
    for sid, users, rule_ids in (("stations", stations, ["station_all"]),
                                 ("operators", operators, ["read_declare", "read_data", "command_query", "command_reply"]),
                                 ("viewers", viewers, ["read_declare", "read_data"])):
        if users:
            subjects.append({"id": sid, "usernames": list(users)})
            policies.append({"id": f"{sid}_policy", "rules": rule_ids, "subjects": [sid]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


def router_options(prefix: str, credentials_file: str, stations: list[str], operators: list[str], viewers: list[str],
                   tls: dict | None = None) -> dict[str, str]:
    """`[bus] zenoh` entries (json5 key -> json5 value) of the router: auth, ACL, optional TLS.

    `tls`: {"certificate", "private_key", "root_ca"} paths of the router's TLS identity.
    """
    opts = {
        "transport/auth/usrpwd/dictionary_file": json.dumps(str(credentials_file)),
        "access_control": json.dumps(acl_config(prefix, stations, operators, viewers)),
    }
    if tls:
        opts["transport/link/tls"] = json.dumps({"listen_certificate": str(tls["certificate"]),
                                                 "listen_private_key": str(tls["private_key"]),
                                                 "root_ca_certificate": str(tls["root_ca"])})
    return opts


def client_options(user: str, password: str, root_ca: str | None = None) -> dict[str, str]:
    """`[bus] zenoh` entries of a station or console: its credentials and the CA to trust."""
    opts = {"transport/auth/usrpwd": json.dumps({"user": user, "password": password})}
    if root_ca:
        opts["transport/link/tls/root_ca_certificate"] = json.dumps(str(root_ca))
    return opts


def _toml_str(s: str) -> str:
    return json.dumps(s)  # a JSON string is a valid TOML basic string


def bus_toml(mode: str, prefix: str, listen: list[str], connect: list[str], zenoh: dict[str, str]) -> str:
    """A `[bus]` table for a station config (or a bus-only file for router and consoles)."""
    lines = ["[bus]", f"mode = {_toml_str(mode)}", f"prefix = {_toml_str(prefix)}",
             f"listen = [{', '.join(_toml_str(e) for e in listen)}]",
             f"connect = [{', '.join(_toml_str(e) for e in connect)}]", "multicast_scouting = false", "",
             "[bus.zenoh]"]
    lines += [f"{_toml_str(k)} = {_toml_str(v)}" for k, v in zenoh.items()]
    return "\n".join(lines) + "\n"


def router_json5(listen: list[str], options: dict[str, str]) -> str:
    """A whole zenoh config for `zenohd -c` with the same options."""
    conf: dict = {"mode": "router", "listen": {"endpoints": listen}, "scouting": {"multicast": {"enabled": False}}}
    for key, value in options.items():
        node = conf
        parts = key.split("/")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = json.loads(value)
    return json.dumps(conf, indent=2) + "\n"


def _openssl(*args: str) -> None:
    try:
        subprocess.run(["openssl", *args], check=True, capture_output=True, timeout=60)
    except FileNotFoundError:
        raise UserError("access: the openssl command is needed to make TLS certificates (or use --no-tls)") from None
    except subprocess.CalledProcessError as exc:
        raise UserError(f"access: openssl {args[0]} failed: {exc.stderr.decode(errors='replace').strip()}") from None


def make_certificates(folder: Path, hosts: list[str], days: int = 825) -> dict[str, Path]:
    """A private CA and a router certificate for `hosts` (names or IP addresses), ECDSA P-256."""
    folder.mkdir(parents=True, exist_ok=True)
    ca, ca_key = folder / "ca.pem", folder / "ca-key.pem"
    cert, key, csr = folder / "router.pem", folder / "router-key.pem", folder / "router.csr"
    ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]
    _openssl("req", "-x509", *ec, "-keyout", str(ca_key), "-out", str(ca), "-days", str(days), "-subj",
             "/CN=groundstation-lab-ca")
    _openssl("req", *ec, "-keyout", str(key), "-out", str(csr), "-subj", "/CN=groundstation-router")
    san = ",".join(("IP:" if h.replace(".", "").isdigit() or ":" in h else "DNS:") + h for h in hosts)
    ext = folder / "router-ext.cnf"
    ext.write_text(f"subjectAltName={san}\nbasicConstraints=CA:FALSE\nkeyUsage=digitalSignature,keyEncipherment\n"
                   "extendedKeyUsage=serverAuth\n")
    _openssl("x509", "-req", "-in", str(csr), "-CA", str(ca), "-CAkey", str(ca_key), "-CAcreateserial",
             "-out", str(cert), "-days", str(days), "-extfile", str(ext))
    for p in (csr, ext, folder / "ca.srl"):
        p.unlink(missing_ok=True)
    for p in (ca_key, key):
        os.chmod(p, 0o600)
    return {"certificate": cert, "private_key": key, "root_ca": ca}


@dataclass
class LabFiles:
    """What `generate_lab` wrote, and every user's password."""

    folder: Path
    router_toml: Path
    router_json5: Path
    station_toml: Path
    client_tomls: dict[str, Path]
    passwords: dict[str, str]
    router_endpoint: str
    tls: dict[str, Path] = field(default_factory=dict)


def generate_lab(folder: str | Path, host: str = "127.0.0.1", port: int = 7447, prefix: str = "gs",
                 station: str = "station", operators: list[str] | None = None, viewers: list[str] | None = None,
                 tls: bool = True, listen_host: str | None = None) -> LabFiles:
    """Write every file a lab needs: certificates, credentials, router and client configs.

    Passwords are random (secrets.token_urlsafe): they are credentials, not simulation seeds.
    """
    operators = list(operators if operators is not None else ["operator"])
    viewers = list(viewers or [])
    users = [station, *operators, *viewers]
    for u in users:
        if not u or not all(ch.isalnum() or ch in "-_" for ch in u):
            raise UserError(f"access: user name {u!r} must be letters, digits, - or _")
    if len(set(users)) != len(users):
        raise UserError("access: user names must be distinct (station, operators, viewers)")
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    proto = "tls" if tls else "tcp"
    endpoint = f"{proto}/{host}:{port}"
    listen = [f"{proto}/{listen_host or host}:{port}"]
    certs = make_certificates(out, sorted({host, "localhost", "127.0.0.1"})) if tls else {}
    passwords = {u: secrets.token_urlsafe(18) for u in users}
    creds = out / "credentials.txt"
    creds.write_text("".join(f"{u}:{p}\n" for u, p in passwords.items()))
    os.chmod(creds, 0o600)
    ropts = router_options(prefix, str(creds.resolve()), [station], operators, viewers,
                           {k: str(v.resolve()) for k, v in certs.items()} if tls else None)
    router_toml = out / "router.toml"
    router_toml.write_text("# groundstation router --config router.toml --listen " + listen[0] + "\n"
                           + bus_toml("peer", prefix, listen, [], ropts))
    rjson = out / "router.json5"
    rjson.write_text(router_json5(listen, ropts))
    ca = str(certs["root_ca"].resolve()) if tls else None
    station_toml = out / "station-bus.toml"
    station_toml.write_text("# paste into the station config (replaces its [bus] table)\n"
                            + bus_toml("client", prefix, [], [endpoint], client_options(station, passwords[station], ca)))
    clients = {}
    for role, names in (("operator", operators), ("viewer", viewers)):
        for u in names:
            p = out / f"{role}-{u}.toml"
            p.write_text(f"# {role} {u}: groundstation cmd|status --config {p.name}\n"
                         + bus_toml("client", prefix, [], [endpoint], client_options(u, passwords[u], ca)))
            os.chmod(p, 0o600)
            clients[u] = p
    os.chmod(station_toml, 0o600)
    return LabFiles(out, router_toml, rjson, station_toml, clients, passwords, endpoint, certs)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m groundstation.interop.access", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("init", help="write certificates, credentials and configs for router, station and consoles")
    p.add_argument("folder")
    p.add_argument("--host", default="127.0.0.1", help="address or name the clients use to reach the router")
    p.add_argument("--listen-host", help="address the router listens on (default: --host; 0.0.0.0 for every interface)")
    p.add_argument("--port", type=int, default=7447)
    p.add_argument("--prefix", default="gs")
    p.add_argument("--station", default="station", help="the station's user name")
    p.add_argument("--operator", action="append", help="operator user (repeatable; default: operator)")
    p.add_argument("--viewer", action="append", default=[], help="read-only user (repeatable)")
    p.add_argument("--no-tls", action="store_true", help="user/password over plain TCP (a trusted network only)")
    args = ap.parse_args(argv)
    try:
        if not 1 <= args.port <= 65535:
            raise UserError(f"--port {args.port}: must be 1..65535")
        lab = generate_lab(args.folder, args.host, args.port, args.prefix, args.station, args.operator, args.viewer,
                           tls=not args.no_tls, listen_host=args.listen_host)
    except UserError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {lab.folder}: router {lab.router_toml.name} / {lab.router_json5.name}, station {lab.station_toml.name}, "
          f"clients {', '.join(p.name for p in lab.client_tomls.values())}; router endpoint {lab.router_endpoint}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
