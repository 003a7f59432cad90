"""`taskctl check-config FILE`: say what is wrong with a Zenoh JSON5 config or a serve TOML config.

A Zenoh config (``.json5``, ``.json``, ``.yaml``) is first parsed by Zenoh itself
(`zenoh.Config.from_file`), so the file means exactly what it means to a router or a session;
Zenoh's own error is reported in one line. Then taskctl's checks, which Zenoh does not make at
parse time (some it makes only when a session opens, some never):

- multicast scouting set on is an error unless ``--allow-multicast``; left unset it is a
  warning (taskctl's own sessions turn it off, but zenohd and other Zenoh programs turn it on);
- with a ``tls/`` or ``quic/`` endpoint, every TLS file named in ``transport/link/tls`` exists,
  is readable and holds PEM; a TLS listener has its key and certificate; mTLS has a client key;
- ``access_control``: policies name declared rules and subjects; ids are unique; a secure config
  (TLS or access control) should deny by default; subjects by certificate name need mTLS and
  subjects by user name need ``transport/auth/usrpwd``;
- a listener on ``0.0.0.0`` or ``[::]`` (every interface) is flagged;
- private keys and password files readable by other users are flagged.

A serve config (``.toml``, or a Zenoh file with ``metadata.taskctl``) is loaded with
`taskctl.serve.config.load_serve_config`, exactly as ``taskctl serve --config`` loads it (so its
``[envelope.<robot>]`` tables and goal rate limits are validated); then, as ``taskctl serve``
does at start, each ``[envelope.<robot>]``, ``[collision.<robot>]`` and ``[stack.<robot>]``
must name a robot of its robot files and each ``[stack.<robot>]`` is built against its robot
(its joints, frames, limits and levels); the Zenoh file it names (``[zenoh] config``) is then
checked as above.

Every finding is one line, ``FILE: error: ...`` or ``FILE: warning: ...``, on stderr. Exit
status: 0 when there is no error (warnings allowed; ``--strict`` makes them errors), 2 otherwise.

Zenoh's own format is validated with
Zenoh's own parser is its purpose; it never opens a session.
"""

from __future__ import annotations

import argparse
import os
import re
import stat
import sys
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from taskctl.errors import ConfigError, TaskctlError
from taskctl.exit_codes import EXIT_BAD_INPUT, EXIT_OK
from taskctl.link.session import parse_zenoh_config

ZENOH_SUFFIXES = (".json5", ".json", ".yaml", ".yml")
TLS_PROTOCOLS = ("tls", "quic")
# transport/link/tls keys that name a file, with the *_base64 key that can replace each.
TLS_FILE_KEYS = (
    "root_ca_certificate",
    "listen_private_key",
    "listen_certificate",
    "connect_private_key",
    "connect_certificate",
)
PRIVATE_KEYS = ("listen_private_key", "connect_private_key")
ANY_ADDRESS = ("0.0.0.0", "::", "[::]")

Severity = Literal["error", "warning"]


@dataclass(frozen=True)
class Finding:
    """One problem found in a config file: its severity and a one-line message."""

    severity: Severity
    message: str

    def format(self, path: str | os.PathLike[str]) -> str:
        """Return ``PATH: severity: message``."""
        return f"{os.fspath(path)}: {self.severity}: {self.message}"


def _error(message: str) -> Finding:
    return Finding("error", message)


def _warning(message: str) -> Finding:
    return Finding("warning", message)


# --- entry points ---------------------------------------------------------------------------


def check_file(
    path: str | os.PathLike[str],
    *,
    allow_multicast: bool = False,
    overrides: Sequence[str] = (),
) -> list[Finding]:
    """Check a Zenoh JSON5/JSON/YAML config or a serve TOML config, chosen by the file suffix.

    `overrides` are ``KEY:VALUE`` strings applied to a Zenoh config after loading it, as
    ``zenohd --cfg KEY:VALUE`` and `zenoh.Config.insert_json5` do (VALUE is JSON5).
    """
    p = Path(path)
    if not p.is_file():
        return [_error("no such file" if not p.exists() else "not a regular file")]
    if not os.access(p, os.R_OK):
        return [_error("file is not readable")]
    if p.suffix.lower() == ".toml":
        return check_serve_config(p, allow_multicast=allow_multicast)
    if p.suffix.lower() not in ZENOH_SUFFIXES:
        kinds = ", ".join([*ZENOH_SUFFIXES, ".toml"])
        return [_error(f"unknown config type {p.suffix!r}; expected one of {kinds}")]
    return check_zenoh_config(p, allow_multicast=allow_multicast, overrides=overrides)


def check_zenoh_config(
    path: Path, *, allow_multicast: bool = False, overrides: Sequence[str] = ()
) -> list[Finding]:
    """Parse `path` with Zenoh, apply `overrides` (``KEY:VALUE``), then taskctl's checks."""
    try:
        get = parse_zenoh_config(path, overrides)
    except ConfigError as exc:
        return [_error(str(exc))]

    sections = {
        "mode": get("mode"),
        "listen": get("listen/endpoints"),
        "connect": get("connect/endpoints"),
        "multicast": get("scouting/multicast/enabled"),
        "protocols": get("transport/link/protocols"),
        "tls": get("transport/link/tls"),
        "usrpwd": get("transport/auth/usrpwd"),
        "access_control": get("access_control"),
    }
    findings = check_zenoh_values(sections, allow_multicast=allow_multicast)
    metadata = get("metadata")
    if isinstance(metadata, dict) and "taskctl" in metadata:  # also a serve config
        findings += check_serve_config(path, allow_multicast=allow_multicast)
    return findings


def check_zenoh_values(values: dict[str, Any], *, allow_multicast: bool = False) -> list[Finding]:
    """Apply taskctl's checks to values read from a parsed Zenoh config (see check_zenoh_config).

    `values` holds ``mode``, ``listen`` and ``connect`` (endpoints: a list, or a dict per mode),
    ``multicast`` (bool or None), ``protocols``, ``tls``, ``usrpwd`` and ``access_control``
    (dicts as Zenoh's ``get_json`` returns them; None where unset).
    """
    mode = values.get("mode") or "peer"
    listen = _endpoints(values.get("listen"), mode)
    connect = _endpoints(values.get("connect"), mode)
    tls: dict[str, Any] = values.get("tls") or {}
    acl: dict[str, Any] = values.get("access_control") or {}
    uses_tls = any(_protocol(ep) in TLS_PROTOCOLS for ep in [*listen, *connect])
    acl_on = bool(acl.get("enabled"))

    findings = list(_check_multicast(values.get("multicast"), allow_multicast))
    findings += _check_listen(listen)
    if uses_tls:
        findings += _check_tls(tls, listen, connect)
    if acl_on:
        findings += _check_access_control(acl, tls, values.get("usrpwd") or {})
    elif acl.get("rules") or acl.get("policies"):
        findings.append(_warning("access_control has rules but enabled is not true: not applied"))
    if mode == "router" and uses_tls and not acl_on:
        findings.append(
            _warning(
                "secure router without access_control: any client the TLS layer admits may "
                "put and subscribe to every key"
            )
        )
    findings += _check_usrpwd(values.get("usrpwd") or {})
    return findings


def check_serve_config(path: Path, *, allow_multicast: bool = False) -> list[Finding]:
    """Load a serve config as `taskctl serve --config` does; check the Zenoh file it names."""
    from taskctl.serve.config import load_serve_config

    try:
        config = load_serve_config(path)
    except TaskctlError as exc:
        return [_error(_strip_prefix(str(exc), path))]
    findings = _check_robot_tables(config)
    zenoh_file = config.link.config_file
    if zenoh_file is None or zenoh_file == path:
        return findings
    return findings + [
        Finding(f.severity, f"zenoh.config {zenoh_file}: {f.message}")
        for f in check_zenoh_config(zenoh_file, allow_multicast=allow_multicast)
    ]


def _check_robot_tables(config: Any) -> list[Finding]:
    """The per-robot tables as `taskctl serve` checks them at start (the first problem).

    [envelope.<robot>], [collision.<robot>] and [stack.<robot>] must name a robot served, and
    each [stack.<robot>] is built against its robot (`stack_config.initial_stack`, as serve
    builds it): an unknown joint or frame, a target outside the limits, a level left empty.
    """
    from taskctl.model.robot_model import load_robot
    from taskctl.serve.config import ALL_ROBOTS
    from taskctl.serve.stack_config import initial_stack
    from urdf_gen.errors import UrdfGenError
    from urdf_gen.loader import load_robot_file

    names = []
    for robot_file in config.robots:
        try:
            names.append(load_robot_file(robot_file).name)
        except UrdfGenError as exc:
            return [_error(f"robot file: {exc}")]
    for robot_file, name in zip(config.robots, names, strict=True):
        spec = config.stacks.get(name)
        if spec is None:
            continue
        try:
            initial_stack(load_robot(robot_file)[0], spec, config.source)
        except (TaskctlError, UrdfGenError) as exc:
            return [_error(_strip_prefix(str(exc), Path(config.source)))]
    tables = (("envelope", config.envelopes), ("collision", config.collisions))
    for table, named in (*tables, ("stack", config.stacks)):
        unknown = [n for n in named if n != ALL_ROBOTS and n not in names]
        if unknown:
            return [
                _error(f"{table}.{unknown[0]} names no robot served; robots: {', '.join(names)}")
            ]
    return []


# --- the checks -----------------------------------------------------------------------------


def _check_multicast(enabled: Any, allow: bool) -> Iterator[Finding]:
    if allow or enabled is False:
        return
    if enabled is None:
        yield _warning(
            "scouting/multicast/enabled is not set: taskctl turns multicast off, but zenohd "
            "and other Zenoh programs turn it on; set it to false"
        )
    else:
        yield _error(
            "multicast scouting is enabled (scouting/multicast/enabled: true): robots on one "
            "network can find each other's routers; set it to false, or pass --allow-multicast"
        )


def _check_listen(listen: list[str]) -> Iterator[Finding]:
    for ep in listen:
        if _host(ep) in ANY_ADDRESS:
            yield _warning(
                f"listen endpoint {ep!r} accepts connections on every network interface; "
                "name the interface's address (e.g. 127.0.0.1 or the LAN address)"
            )


def _check_tls(tls: dict[str, Any], listen: list[str], connect: list[str]) -> Iterator[Finding]:
    seen: set[str] = set()
    for key in TLS_FILE_KEYS:
        name = tls.get(key)
        if name and str(name) not in seen:  # the same key file may serve listen and connect
            seen.add(str(name))
            yield from _check_pem_file(
                f"transport/link/tls/{key}", str(name), private=key in PRIVATE_KEYS
            )

    def given(key: str) -> bool:
        return bool(tls.get(key) or tls.get(f"{key}_base64"))

    mtls = tls.get("enable_mtls") is True
    if any(_protocol(ep) in TLS_PROTOCOLS for ep in listen):
        for key in ("listen_private_key", "listen_certificate"):
            if not given(key):
                yield _error(f"a tls listen endpoint needs transport/link/tls/{key}")
        if mtls and not given("root_ca_certificate"):
            yield _error("enable_mtls on a listener needs transport/link/tls/root_ca_certificate")
    if any(_protocol(ep) in TLS_PROTOCOLS for ep in connect):
        if not given("root_ca_certificate"):
            yield _warning(
                "tls connect endpoint without transport/link/tls/root_ca_certificate: the "
                "system's public CAs are trusted, not yours"
            )
        if mtls:
            for key in ("connect_private_key", "connect_certificate"):
                if not given(key):
                    yield _error(
                        f"enable_mtls on a tls connect endpoint needs transport/link/tls/{key}"
                    )
    if not mtls and (given("connect_certificate") or given("connect_private_key")):
        yield _warning(
            "a client certificate is configured but transport/link/tls/enable_mtls is not true: "
            "it is never presented, and a router with mTLS refuses this session"
        )
    if tls.get("verify_name_on_connect") is False:
        yield _warning(
            "verify_name_on_connect is false: any certificate from the CA can impersonate the "
            "router"
        )


def _check_access_control(
    acl: dict[str, Any], tls: dict[str, Any], usrpwd: dict[str, Any]
) -> Iterator[Finding]:
    if acl.get("default_permission", "deny") != "deny":
        yield _warning(
            "access_control/default_permission is 'allow': everything not denied by a rule is "
            "allowed; a secure config denies by default"
        )
    rules = acl.get("rules") or []
    subjects = acl.get("subjects") or []
    policies = acl.get("policies") or []
    rule_ids = list(_ids(rules))
    subject_ids = list(_ids(subjects))
    for kind, ids in (("rule", rule_ids), ("subject", subject_ids)):
        for dup in sorted({i for i in ids if ids.count(i) > 1}):
            yield _error(f"access_control: {kind} id {dup!r} is declared more than once")
    used_rules: set[str] = set()
    used_subjects: set[str] = set()
    for n, policy in enumerate(policies):
        label = f"policy {policy.get('id')!r}" if policy.get("id") else f"policy #{n}"
        for rid in policy.get("rules") or []:
            used_rules.add(rid)
            if rid not in rule_ids:
                yield _error(
                    f"access_control: {label} names rule {rid!r}, which is not declared; "
                    f"rules: {rule_ids}"
                )
        for sid in policy.get("subjects") or []:
            used_subjects.add(sid)
            if sid not in subject_ids:
                yield _error(
                    f"access_control: {label} names subject {sid!r}, which is not declared; "
                    f"subjects: {subject_ids}"
                )
    for rid in rule_ids:
        if rid not in used_rules:
            yield _warning(f"access_control: rule {rid!r} is in no policy: it is never applied")
    for sid in subject_ids:
        if sid not in used_subjects:
            yield _warning(f"access_control: subject {sid!r} is in no policy: it is never used")
    by_cert = [s.get("id") for s in subjects if s.get("cert_common_names")]
    if by_cert and tls.get("enable_mtls") is not True:
        yield _warning(
            f"access_control: subjects {by_cert} match certificate names but "
            "transport/link/tls/enable_mtls is not true: no client shows a certificate"
        )
    by_user = [s.get("id") for s in subjects if s.get("usernames")]
    if by_user and not usrpwd.get("dictionary_file"):
        yield _warning(
            f"access_control: subjects {by_user} match user names but "
            "transport/auth/usrpwd/dictionary_file is not set: nobody can authenticate as them"
        )


def _check_usrpwd(usrpwd: dict[str, Any]) -> Iterator[Finding]:
    if usrpwd.get("password") and not usrpwd.get("user"):
        yield _error("transport/auth/usrpwd has a password but no user")
    name = usrpwd.get("dictionary_file")
    if name:
        yield from _check_secret_file("transport/auth/usrpwd/dictionary_file", str(name))


def _check_pem_file(key: str, name: str, *, private: bool) -> Iterator[Finding]:
    p = Path(name)
    if not p.is_file():
        yield _error(f"{key}: file {name!r} does not exist")
        return
    try:
        head = p.read_bytes()[:65536]
    except OSError as exc:
        yield _error(f"{key}: file {name!r} cannot be read: {exc.strerror}")
        return
    if b"-----BEGIN " not in head:
        yield _error(f"{key}: file {name!r} is not PEM (no '-----BEGIN' line)")
    if private:
        yield from _check_mode(key, p)


def _check_secret_file(key: str, name: str) -> Iterator[Finding]:
    p = Path(name)
    if not p.is_file():
        yield _error(f"{key}: file {name!r} does not exist")
        return
    if not os.access(p, os.R_OK):
        yield _error(f"{key}: file {name!r} cannot be read")
        return
    yield from _check_mode(key, p)


def _check_mode(key: str, p: Path) -> Iterator[Finding]:
    mode = p.stat().st_mode
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        yield _warning(
            f"{key}: {str(p)!r} is accessible to other users (mode {stat.S_IMODE(mode):o}); "
            "chmod 600"
        )


# --- helpers --------------------------------------------------------------------------------


def _endpoints(value: Any, mode: str) -> list[str]:
    """Endpoints as a list: Zenoh allows a list or a dict per mode (router/peer/client)."""
    if isinstance(value, dict):
        value = value.get(mode) or []
    if not isinstance(value, list):
        return []
    return [str(v) for v in value]


def _protocol(endpoint: str) -> str:
    return endpoint.split("/", 1)[0].lower()


def _host(endpoint: str) -> str:
    """The host of ``proto/host:port[?metadata][#config]``, brackets kept for IPv6."""
    address = re.split(r"[?#]", endpoint.split("/", 1)[-1], maxsplit=1)[0]
    return address.rsplit(":", 1)[0] if ":" in address else address


def _ids(items: Iterable[dict[str, Any]]) -> Iterator[str]:
    for item in items:
        if item.get("id") is not None:
            yield str(item["id"])


def _strip_prefix(message: str, path: Path) -> str:
    """Drop a leading ``PATH: `` (config.py's messages start with it; ours add it again)."""
    prefix = f"{path}: "
    return message[len(prefix) :] if message.startswith(prefix) else message


# --- the command ----------------------------------------------------------------------------


def check_config_command(args: argparse.Namespace) -> int:
    """Run `taskctl check-config`: print each finding on stderr, ``FILE: ok`` on stdout."""
    status = EXIT_OK
    for path in args.files:
        findings = check_file(path, allow_multicast=args.allow_multicast, overrides=args.cfg)
        for finding in findings:
            print(finding.format(path), file=sys.stderr)
        failed = [f for f in findings if f.severity == "error" or args.strict]
        if failed:
            status = EXIT_BAD_INPUT
        else:
            warnings = len(findings)
            print(
                f"{path}: ok"
                + (f" ({warnings} warning{'s' * (warnings != 1)})" if warnings else "")
            )
    return status
