"""`taskctl check-config`: good configs exit 0, each bad one exits 2 with one line naming it."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from taskctl.cli.main import main
from taskctl.link.zenoh_errors import zenoh_error_line
from taskctl.serve.check_config import check_file

REPO = Path(__file__).resolve().parents[2]
SECURE = REPO / "deploy" / "secure"
INSTALLED_TLS = "/etc/taskctl/tls"  # where the deploy files expect the certificates


@pytest.fixture(scope="module")
def certs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The test CA and role certificates, made by deploy/make-certs.sh (fails without openssl)."""
    if shutil.which("openssl") is None:
        pytest.fail("openssl is not installed: check-config tests need it to make certificates")
    out = tmp_path_factory.mktemp("certs")
    subprocess.run(
        ["bash", str(REPO / "deploy" / "make-certs.sh"), str(out)], check=True, capture_output=True
    )
    return out


def deploy_copy(tmp_path: Path, certs: Path, name: str, *edits: tuple[str, str]) -> Path:
    """deploy/secure/`name` with the certificate folder moved to `certs` and `edits` applied."""
    text = (SECURE / name).read_text().replace(INSTALLED_TLS, str(certs))
    for old, new in edits:
        if old not in text:
            raise ValueError(f"{old!r} is not in {name}")
        text = text.replace(old, new)
    path = tmp_path / name
    path.write_text(text)
    return path


def run_check(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, list[str]]:
    """Run `taskctl check-config ARGS` in process; return the exit code and the stderr lines."""
    code = main(["check-config", *args])
    return code, capsys.readouterr().err.splitlines()


# --- good configs -------------------------------------------------------------------------


def test_deploy_router_passes_with_paths_overridden_like_zenohd(certs: Path) -> None:
    """The shipped router file, paths given as zenohd --cfg would, exits 0 (as a subprocess)."""
    overrides = [
        f'transport/link/tls/{key}:"{certs / name}"'
        for key, name in [
            ("root_ca_certificate", "ca.crt"),
            ("listen_private_key", "router.key"),
            ("listen_certificate", "router.crt"),
            ("connect_private_key", "router.key"),
            ("connect_certificate", "router.crt"),
        ]
    ]
    cmd = [
        sys.executable,
        "-m",
        "taskctl.cli.main",
        "check-config",
        str(SECURE / "router-secure.json5"),
    ]
    for override in overrides:
        cmd += ["--cfg", override]
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=60, check=False)
    assert (result.returncode, result.stderr) == (0, "")
    assert result.stdout.strip().endswith("router-secure.json5: ok")


@pytest.mark.parametrize(
    "name",
    ["router-secure.json5", "controller.json5", "robot.json5", "client.json5", "operator.json5"],
)
def test_deploy_file_passes_with_its_certificates(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, certs: Path, name: str
) -> None:
    """Every shipped secure config, with certificates present, has no error and no warning."""
    path = deploy_copy(tmp_path, certs, name)
    assert run_check(capsys, "--strict", str(path)) == (0, [])


def test_deploy_file_without_installed_certificates_names_the_missing_file() -> None:
    """Out of the box (nothing in /etc/taskctl/tls), the missing CA is reported as an error."""
    findings = check_file(SECURE / "client.json5")
    errors = [f.message for f in findings if f.severity == "error"]
    assert f"transport/link/tls/root_ca_certificate: file '{INSTALLED_TLS}/ca.crt'" in errors[0]


def test_plain_local_peer_config_passes(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    """A non-TLS loopback config with multicast off is valid, with nothing to warn about."""
    path = tmp_path / "peer.json5"
    path.write_text(
        '{mode: "peer", listen: {endpoints: ["tcp/127.0.0.1:7447"]},'
        " scouting: {multicast: {enabled: false}}}"
    )
    assert run_check(capsys, str(path)) == (0, [])


# --- bad configs: exit 2, one line naming the problem --------------------------------------


def test_syntax_error_is_zenohs_message_in_one_line(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, certs: Path
) -> None:
    """A JSON5 syntax error: Zenoh's report, with line and column, on one line."""
    path = deploy_copy(tmp_path, certs, "client.json5", ('mode: "client",', 'mode: "client" ;'))
    code, lines = run_check(capsys, str(path))
    assert code == 2
    assert len(lines) == 1
    assert lines[0].startswith(f"{path}: error: zenoh rejects the config: line ")


def test_unknown_key_is_zenohs_message(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    """A misspelt key: Zenoh names it and lists the valid ones, without its Rust location."""
    path = tmp_path / "typo.json5"
    path.write_text('{mode: "client", scouting: {multicast: {enable: false}}}')
    code, lines = run_check(capsys, str(path))
    assert code == 2
    assert len(lines) == 1
    assert "unknown field `enable`, expected one of" in lines[0]
    assert ".rs:" not in lines[0]


def test_missing_certificate_file(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, certs: Path
) -> None:
    """A TLS file that does not exist is named with its key."""
    path = deploy_copy(tmp_path, certs, "robot.json5", ("robot.crt", "robot-missing.crt"))
    code, lines = run_check(capsys, str(path))
    assert code == 2
    assert lines == [
        f"{path}: error: transport/link/tls/connect_certificate: file "
        f"'{certs / 'robot-missing.crt'}' does not exist"
    ]


def test_file_that_is_not_pem(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, certs: Path
) -> None:
    """A TLS file that exists but holds no PEM block is an error."""
    garbage = tmp_path / "ca.crt"
    garbage.write_bytes(b"\x00not a certificate\n")
    path = deploy_copy(tmp_path, certs, "client.json5", (f"{certs}/ca.crt", str(garbage)))
    code, lines = run_check(capsys, str(path))
    assert code == 2
    assert len(lines) == 1
    assert "root_ca_certificate" in lines[0]
    assert "is not PEM" in lines[0]


def test_multicast_on_is_an_error(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, certs: Path
) -> None:
    """Multicast scouting turned on is refused, unless --allow-multicast says it is meant."""
    path = deploy_copy(
        tmp_path,
        certs,
        "operator.json5",
        ("multicast: { enabled: false }", "multicast: { enabled: true }"),
    )
    code, lines = run_check(capsys, str(path))
    assert code == 2
    assert len(lines) == 1
    assert lines[0].startswith(f"{path}: error: multicast scouting is enabled")
    assert run_check(capsys, "--allow-multicast", str(path)) == (0, [])


def test_multicast_left_at_zenohs_default_is_a_warning(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, certs: Path
) -> None:
    """Multicast unset: a warning (taskctl turns it off, zenohd would not); --strict fails."""
    path = deploy_copy(
        tmp_path, certs, "operator.json5", ("    multicast: { enabled: false },\n", "")
    )
    code, lines = run_check(capsys, str(path))
    assert code == 0
    assert len(lines) == 1
    assert "warning: scouting/multicast/enabled is not set" in lines[0]
    assert run_check(capsys, "--strict", str(path))[0] == 2


def test_unknown_subject_in_a_policy(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, certs: Path
) -> None:
    """A policy naming an undeclared subject is an error that lists the declared ones."""
    path = deploy_copy(
        tmp_path, certs, "router-secure.json5", ('subjects: ["robot"],', 'subjects: ["robots"],')
    )
    code, lines = run_check(capsys, str(path))
    assert code == 2
    assert len(lines) == 2  # the typo, and the real subject left without a policy
    assert lines[0] == (
        f"{path}: error: access_control: policy 'robot' names subject 'robots', which is not "
        "declared; subjects: ['controller', 'robot', 'client-goal', 'operator']"
    )
    assert lines[1] == (
        f"{path}: warning: access_control: subject 'robot' is in no policy: it is never used"
    )


def test_unknown_rule_in_a_policy(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, certs: Path
) -> None:
    """A policy naming an undeclared rule is an error (Zenoh itself refuses it only at open)."""
    path = deploy_copy(
        tmp_path,
        certs,
        "router-secure.json5",
        ('"robot-in", "robot-sub', '"robot-inn", "robot-sub'),
    )
    code, lines = run_check(capsys, str(path))
    assert code == 2
    assert lines[0].startswith(
        f"{path}: error: access_control: policy 'robot' names rule 'robot-inn', which is not"
    )


def test_toml_syntax_error(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    """A serve config that is not TOML exits 2 with the TOML parser's reason."""
    path = tmp_path / "serve.toml"
    path.write_text('rate_hz = 500\nrobots = ["ur5"\n')
    code, lines = run_check(capsys, str(path))
    assert code == 2
    assert lines == [f"{path}: error: not valid TOML: Unclosed array (at end of document)"]


def write_serve_toml(tmp_path: Path, zenoh_file: Path) -> Path:
    path = tmp_path / "serve.toml"
    path.write_text(
        f'robots = ["{REPO / "robots" / "ur5.dh"}"]\nrate_hz = 500\n'
        f'[zenoh]\nconfig = "{zenoh_file}"\n'
    )
    return path


def test_serve_toml_with_a_secure_zenoh_file_passes(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, certs: Path
) -> None:
    """A serve config naming the controller's secure Zenoh file is valid, both files checked."""
    zenoh_file = deploy_copy(tmp_path, certs, "controller.json5")
    assert run_check(capsys, "--strict", str(write_serve_toml(tmp_path, zenoh_file))) == (0, [])


def test_serve_toml_reports_problems_of_its_zenoh_file(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, certs: Path
) -> None:
    """A bad Zenoh file named by a serve config is reported, naming both."""
    zenoh_file = deploy_copy(tmp_path, certs, "controller.json5", ("controller.key", "nope.key"))
    code, lines = run_check(capsys, str(write_serve_toml(tmp_path, zenoh_file)))
    assert code == 2
    assert lines == [
        f"{tmp_path / 'serve.toml'}: error: zenoh.config {zenoh_file}: "
        f"transport/link/tls/connect_private_key: file '{certs / 'nope.key'}' does not exist"
    ]


def test_serve_toml_with_an_unknown_key(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    """taskctl.serve.config's own validation is reported in the same one-line form."""
    path = tmp_path / "serve.toml"
    path.write_text(f'robots = ["{REPO / "robots" / "ur5.dh"}"]\nrate = 500\n')
    code, lines = run_check(capsys, str(path))
    assert code == 2
    assert len(lines) == 1
    assert lines[0].startswith(f"{path}: error: unknown key 'rate'")


def test_missing_file(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    """A path that does not exist exits 2."""
    path = tmp_path / "nope.json5"
    assert run_check(capsys, str(path)) == (2, [f"{path}: error: no such file"])


# --- warnings: exit 0, or 2 with --strict --------------------------------------------------


def test_default_allow_is_a_warning(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, certs: Path
) -> None:
    """default_permission allow in a secure router warns; --strict makes it fail."""
    path = deploy_copy(
        tmp_path,
        certs,
        "router-secure.json5",
        ('default_permission: "deny"', 'default_permission: "allow"'),
    )
    code, lines = run_check(capsys, str(path))
    assert code == 0
    assert len(lines) == 1
    assert "warning: access_control/default_permission is 'allow'" in lines[0]
    assert run_check(capsys, "--strict", str(path))[0] == 2


def test_listen_on_every_interface_is_a_warning(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, certs: Path
) -> None:
    """A router listening on 0.0.0.0 is flagged, not refused."""
    path = deploy_copy(
        tmp_path, certs, "router-secure.json5", ("tls/localhost:7447", "tls/0.0.0.0:7447")
    )
    code, lines = run_check(capsys, str(path))
    assert code == 0
    assert len(lines) == 1
    assert "warning: listen endpoint 'tls/0.0.0.0:7447' accepts connections on every" in lines[0]


def test_zenoh_error_line_strips_rust_locations() -> None:
    """Zenoh's ' at /path/file.rs:N.' suffixes are dropped, the message kept."""
    raw = "No such file or directory (os error 2) at /root/.cargo/x/lib.rs:1507."
    assert zenoh_error_line(RuntimeError(raw)) == "No such file or directory (os error 2)"
