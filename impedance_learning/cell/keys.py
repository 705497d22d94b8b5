"""``impedance_cell keys``: the cell's certificate authority and a certificate and key for each participant,
made with the ``openssl`` command (the layout of a key directory: ros/secure.py).

``keys init DIR`` makes a new directory holding the CA (``ca.pem``, ``ca.key``) and one certificate and key
per identity of :data:`impedance_learning.ros.secure.IDENTITIES` (the cell's nodes, the orchestrator's probe
and an operator's tools); ``keys add NAME --dir DIR`` adds one more, signed by the same CA; ``keys env DIR
--out PROFILE_DIR`` writes the operator's Fast DDS profile and prints the variables a stock tool needs. Keys are EC
P-256; every file is written owner-only (0600, the directory 0700); nothing that exists is overwritten: an
existing DIR, or an existing NAME, is refused (exit 2).
"""

from __future__ import annotations

import os
import secrets
import shutil
import subprocess
import tempfile
from pathlib import Path

from impedance_learning.core.errors import ConfigError
from impedance_learning.ros.secure import CA_CERT, CA_KEY, IDENTITIES, OPERATOR, certificate, private_key

DAYS = 365  # default validity of a certificate [days]
_EC = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]
_LEAF_EXTENSIONS = ("basicConstraints=critical,CA:FALSE\n"
                    "keyUsage=critical,digitalSignature,keyAgreement\n"
                    "extendedKeyUsage=serverAuth,clientAuth\n")


def _openssl(*args: str, cwd: Path) -> None:
    exe = shutil.which("openssl")
    if exe is None:
        raise ConfigError("keys", "the openssl command is needed and was not found on PATH")
    out = subprocess.run([exe, *args], cwd=cwd, capture_output=True, text=True)
    if out.returncode != 0:
        last = (out.stderr.strip().splitlines() or ["no message"])[-1]
        raise ConfigError("keys", f"openssl {args[0]} failed: {last}")


def _check_name(name: str) -> None:
    if not name or not all(c.isalnum() or c in "_-" for c in name):
        raise ConfigError("NAME", f"must be letters, digits, '_' or '-', got {name!r}")


def _owner_only(directory: Path) -> None:
    directory.chmod(0o700)
    for f in directory.iterdir():
        f.chmod(0o600)


def _sign(directory: Path, name: str, days: int) -> None:
    """``name``.key and ``name``.pem (CN=name) in ``directory``, signed by its CA."""
    _check_name(name)
    csr = f"{name}.csr"
    _openssl("req", "-new", *_EC, "-keyout", private_key(name), "-out", csr, "-subj", f"/CN={name}", cwd=directory)
    (directory / "leaf.ext").write_text(_LEAF_EXTENSIONS)
    _openssl("x509", "-req", "-in", csr, "-CA", CA_CERT, "-CAkey", CA_KEY, "-set_serial",
             str(secrets.randbits(63)), "-days", str(days), "-extfile", "leaf.ext", "-out", certificate(name),
             cwd=directory)
    (directory / csr).unlink()
    (directory / "leaf.ext").unlink()


def init(directory: Path, days: int = DAYS) -> list[str]:
    """A new key directory: the CA and every identity of IDENTITIES. Returns the files written."""
    directory = Path(directory)
    if directory.exists():
        raise ConfigError("DIR", f"{directory} exists: not overwritten (keys add NAME --dir {directory} adds one)")
    if days < 1:
        raise ConfigError("--days", f"must be >= 1, got {days}")
    directory.parent.mkdir(parents=True, exist_ok=True)
    old = os.umask(0o077)
    try:
        work = Path(tempfile.mkdtemp(prefix=f".{directory.name}.", dir=directory.parent))
        try:
            _openssl("req", "-x509", "-new", *_EC, "-keyout", CA_KEY, "-out", CA_CERT, "-days", str(days),
                     "-subj", "/CN=impedance_learning cell CA", "-addext", "basicConstraints=critical,CA:TRUE",
                     "-addext", "keyUsage=critical,keyCertSign,cRLSign", cwd=work)
            for name in IDENTITIES:
                _sign(work, name, days)
            _owner_only(work)
            work.rename(directory)  # all or nothing
        except BaseException:
            shutil.rmtree(work, ignore_errors=True)
            raise
    finally:
        os.umask(old)
    return sorted(f.name for f in directory.iterdir())


def add(directory: Path, name: str, days: int = DAYS) -> list[str]:
    """One more identity in an existing key directory, signed by its CA. Returns the files written."""
    directory = Path(directory)
    _check_name(name)
    if not (directory / CA_KEY).is_file():
        raise ConfigError("--dir", f"{directory / CA_KEY}: no CA key there (keys init DIR makes one)")
    if (directory / certificate(name)).exists() or (directory / private_key(name)).exists():
        raise ConfigError("NAME", f"{name} exists in {directory}: not overwritten")
    old = os.umask(0o077)
    try:
        work = Path(tempfile.mkdtemp(prefix=f".{name}.", dir=directory))
        try:
            for f in (CA_CERT, CA_KEY):
                shutil.copy(directory / f, work / f)
            _sign(work, name, days)
            for f in (private_key(name), certificate(name)):
                (work / f).chmod(0o600)
                os.link(work / f, directory / f)  # fails rather than replace a file made meanwhile
        finally:
            shutil.rmtree(work, ignore_errors=True)
    finally:
        os.umask(old)
    return [private_key(name), certificate(name)]


def shell_env(directory: Path, out: Path, name: str = OPERATOR, discovery: str | None = None,
              domain: str | None = None) -> list[str]:
    """``keys env``: the profile and OpenSSL configuration of identity ``name`` (an operator's tools: a
    SUPER_CLIENT, which sees the whole cell) written into ``out``, and the shell lines that point a stock
    tool (``ros2 topic list``, Foxglove's bridge) at them."""
    from impedance_learning.ros.dds import cell_profiles_file
    from impedance_learning.ros.secure import DISCOVERY_VAR, KEYS_VAR, configure

    env = {KEYS_VAR: str(Path(directory).resolve())}
    if discovery:
        env[DISCOVERY_VAR] = discovery
    if domain is not None:
        env["ROS_DOMAIN_ID"] = domain
    configure(env, name, base=cell_profiles_file(), into=Path(out).resolve())
    names = ("FASTRTPS_DEFAULT_PROFILES_FILE", "OPENSSL_CONF", "ROS_AUTOMATIC_DISCOVERY_RANGE")
    return [f"export {k}={env[k]}" for k in names] + ["unset ROS_DISCOVERY_SERVER FASTDDS_BUILTIN_TRANSPORTS"]


def main(command: str, directory: str, name: str | None = None, days: int = DAYS, out: str | None = None,
         discovery: str | None = None) -> int:
    """The ``keys`` command: one line on stderr; exit 2 on a refusal."""
    import sys

    try:
        if command == "env":
            lines = shell_env(Path(directory), Path(out), name or OPERATOR, discovery, os.environ.get("ROS_DOMAIN_ID"))
            print("\n".join(lines))
            return 0
        files = init(Path(directory), days) if command == "init" else add(Path(directory), name or "", days)
    except ConfigError as exc:
        print(f"impedance_cell keys {command}: {exc}", file=sys.stderr)
        return 2
    print(f"impedance_cell keys {command}: wrote {', '.join(files)} in {directory} (owner-only)", file=sys.stderr)
    if command == "init":
        print(f"  {CA_KEY} signs new identities (keys add): keep it off the cell's hosts once they have theirs",
              file=sys.stderr)
    return 0
