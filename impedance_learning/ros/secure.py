"""Secure mode: every participant of the cell on Fast DDS's TCPv4 transport with TLS and mutual
authentication, from a key directory made by ``impedance_cell keys init`` (cell/keys.py).

A key directory holds the cell's certificate authority, ``ca.pem`` (and ``ca.key``, needed only to sign
new identities), and for each identity NAME a certificate ``NAME.pem`` (CN=NAME, signed by the CA) and
its private key ``NAME.key``, all owner-only.

A process is put in secure mode by three variables (the orchestrator's ``run --secure DIR`` sets them for
its nodes; a node under ``ros2 run`` is given them by hand): ``IMPEDANCE_CELL_KEYS`` (the key directory),
``IMPEDANCE_CELL_IDENTITY`` (whose certificate: default, the node's name) and ``IMPEDANCE_CELL_DISCOVERY``
(the discovery server's ``ADDRESS:PORT``; default ``127.0.0.1:`` :data:`DISCOVERY_PORT_BASE` + the domain).
:func:`configure` then checks the identity and writes, into a private directory of the process, a Fast DDS
profile generated from the cell's own (config/fastdds_profiles.xml, its writer timings kept) with:

- the TCPv4 transport only (``useBuiltinTransports`` false: no shared memory, no UDP), with TLS: the
  identity's certificate and key, the cell's CA as the only trust anchor, peer verification, TLS 1.2 or
  newer (SSLv2/3, TLS 1.0/1.1 off), Nagle off;
- discovery through Fast DDS's discovery server (``fast-discovery-server``, started by the orchestrator
  with the same transport and its own identity): a node is its CLIENT, an observer (the orchestrator's
  probe, an operator's tools) a SUPER_CLIENT, which is told of every endpoint;
- ``OPENSSL_CONF``, an OpenSSL configuration that makes every TLS context of the process require and
  verify the peer's certificate, also on the accepting side: Fast DDS 2.14 applies its ``verify_mode``
  only to the connections it opens, so without it a participant with no certificate, or one of another
  CA, completed the handshake with a node's listening port and received its samples.

Nothing secret is written: the profile names the files, never their contents.
"""

from __future__ import annotations

import atexit
import os
import shutil
import ssl
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import MutableMapping
from pathlib import Path

from impedance_learning.core.errors import ConfigError
from impedance_learning.executables import NODES

CA_CERT = "ca.pem"
CA_KEY = "ca.key"
OPERATOR = "operator"  # an operator's tools (ros2 topic list/echo, param get)
ORCHESTRATOR = "impedance_cell"  # the orchestrator's probe node
DISCOVERY_SERVER = "discovery"  # the fast-discovery-server the orchestrator starts
VIEW = "view"  # impedance_cell view: the cell for Foxglove (cell/view.py)
# a study's Dask scheduler, workers and client (cell/cluster.py: Dask's TLS, not Fast DDS's)
STUDY_SCHEDULER, STUDY_WORKER, STUDY_CLIENT = "study-scheduler", "study-worker", "study-client"
# the identities ``keys init`` makes: each node of the cell by its default name, the orchestrator, its
# discovery server, an operator, the Foxglove view, and a study's scheduler, workers and client
IDENTITIES = tuple(n.name for n in NODES.values()) + (ORCHESTRATOR, DISCOVERY_SERVER, OPERATOR, VIEW,
                                                      STUDY_SCHEDULER, STUDY_WORKER, STUDY_CLIENT)

# who sees the whole graph (a discovery server's SUPER_CLIENT): the recorder (it subscribes to every topic it
# finds), the orchestrator's probe and an operator's tools; the other nodes are CLIENTs, told of their peers only
OBSERVERS = tuple(n.name for n in NODES.values() if n.records) + (ORCHESTRATOR, OPERATOR, VIEW)

KEYS_VAR = "IMPEDANCE_CELL_KEYS"
IDENTITY_VAR = "IMPEDANCE_CELL_IDENTITY"
DISCOVERY_VAR = "IMPEDANCE_CELL_DISCOVERY"
DISCOVERY_PORT_BASE = 47300  # the discovery server's TCP port, plus ROS_DOMAIN_ID, unless DISCOVERY_VAR says
SERVER_PREFIX = "44.53.00.5f.45.50.52.4f.53.49.4d.41"  # the GUID prefix of fast-discovery-server -i 0
TLS_OPTIONS = ("DEFAULT_WORKAROUNDS", "SINGLE_DH_USE", "NO_COMPRESSION", "NO_SSLV2", "NO_SSLV3", "NO_TLSV1",
               "NO_TLSV1_1")
# every TLS context of a secure process: the peer's certificate required and verified, on both sides
OPENSSL_CONF = """openssl_conf = cell_conf
[cell_conf]
ssl_conf = cell_ssl
[cell_ssl]
system_default = cell_tls
[cell_tls]
VerifyMode = Peer,Request,Require
MinProtocol = TLSv1.2
"""
_NS = "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"


def certificate(name: str) -> str:
    return f"{name}.pem"


def private_key(name: str) -> str:
    return f"{name}.key"


def check_identity(directory: str | os.PathLike, name: str) -> dict[str, Path]:
    """The CA certificate, ``name``'s certificate and private key in ``directory``, checked before Fast DDS
    is given them (it would log and go on, not stop): each file readable and PEM, the key the certificate's,
    and the certificate signed by the CA and valid now, by a TLS handshake in memory between the two (the
    verification Fast DDS's peers will make). Returns the paths; raises ConfigError naming the file."""
    directory = Path(directory)
    files = {"ca": directory / CA_CERT, "cert": directory / certificate(name), "key": directory / private_key(name)}
    for path in files.values():
        try:
            with open(path, "rb") as f:
                head = f.read(4096)
        except OSError as exc:
            raise ConfigError(str(path), f"cannot be read ({exc.strerror})") from None
        if b"-----BEGIN " not in head:
            raise ConfigError(str(path), "not a PEM file")
    client = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
    client.check_hostname = False
    try:
        client.load_verify_locations(cafile=str(files["ca"]))
    except ssl.SSLError as exc:
        raise ConfigError(str(files["ca"]), f"not a CA certificate ({exc.reason or exc})") from None
    server = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
    try:
        server.load_cert_chain(str(files["cert"]), str(files["key"]))
    except ssl.SSLError as exc:
        raise ConfigError(str(files["key"]), f"not the private key of {files['cert'].name} "
                                             f"({exc.reason or exc})") from None
    try:
        _handshake(client, server)
    except ssl.SSLCertVerificationError as exc:
        raise ConfigError(str(files["cert"]), f"refused by {files['ca'].name}: {exc.verify_message}") from None
    except ssl.SSLError as exc:
        raise ConfigError(str(files["cert"]), f"a TLS handshake with it fails ({exc.reason or exc})") from None
    return files


def _handshake(client: ssl.SSLContext, server: ssl.SSLContext) -> None:
    """A TLS handshake between the two contexts through memory buffers; raises what the client's check of
    the server's certificate raises."""
    c_in, c_out, s_in, s_out = (ssl.MemoryBIO() for _ in range(4))
    c = client.wrap_bio(c_in, c_out, server_side=False)
    s = server.wrap_bio(s_in, s_out, server_side=True)
    done = [False, False]
    for _ in range(20):
        for i, end in enumerate((c, s)):
            if not done[i]:
                try:
                    end.do_handshake()
                    done[i] = True
                except ssl.SSLWantReadError:
                    pass
        s_in.write(c_out.read())
        c_in.write(s_out.read())
        if all(done):
            return
    raise ssl.SSLError("the in-memory handshake did not finish")


def discovery_address(env: MutableMapping[str, str]) -> tuple[str, int]:
    """The discovery server's (address, TCP port): ``IMPEDANCE_CELL_DISCOVERY`` or 127.0.0.1 and the
    domain's default port. Raises ConfigError on a malformed value."""
    value = env.get(DISCOVERY_VAR, "")
    if not value:
        domain = env.get("ROS_DOMAIN_ID", "0")
        return "127.0.0.1", DISCOVERY_PORT_BASE + (int(domain) if domain.isdigit() else 0)
    address, _, port = value.rpartition(":")
    parts = address.split(".")
    if not (len(parts) == 4 and all(p.isdigit() and int(p) < 256 for p in parts) and port.isdigit()
            and 0 < int(port) < 65536):
        raise ConfigError(DISCOVERY_VAR, f"must be IPv4ADDRESS:PORT, got {value!r}")
    return address, int(port)


def _el(parent, tag: str, text: str | None = None, **attrib):
    e = ET.SubElement(parent, f"{{{_NS}}}{tag}", attrib)
    if text is not None:
        e.text = text
    return e


def _child(parent, tag: str):
    """``parent``'s child ``tag``, made if it has none."""
    found = parent.find(f"{{{_NS}}}{tag}")
    return found if found is not None else _el(parent, tag)


def _tcp_locator(parent, address: str, port: int) -> None:
    tcp = _el(_el(parent, "locator"), "tcpv4")
    _el(tcp, "address", address)
    _el(tcp, "physical_port", str(port))
    _el(tcp, "port", str(port))  # the logical port equal to the physical one (what ROS_DISCOVERY_SERVER assumes)


def profile_xml(files: dict[str, Path], role: str, address: str, port: int, base: Path | None = None) -> str:
    """The Fast DDS profile of a secure participant: the cell's profile file ``base`` (its writer timings and
    announcement period) with the TLS-only TCPv4 transport and the discovery ``role``: CLIENT or
    SUPER_CLIENT of the server at ``address:port`` (listening on an ephemeral port), or SERVER (listening on
    ``port``, announcing ``address``)."""
    ET.register_namespace("", _NS)
    if base is not None:
        root = ET.parse(base).getroot()
    else:
        root = ET.Element(f"{{{_NS}}}dds")
        _el(_el(_el(root, "profiles"), "participant", profile_name="impedance_learning_participant",
                is_default_profile="true"), "rtps")
    profiles = root.find(f"{{{_NS}}}profiles")
    transports = ET.Element(f"{{{_NS}}}transport_descriptors")
    profiles.insert(0, transports)  # before the participant that names it
    desc = _el(transports, "transport_descriptor")
    _el(desc, "transport_id", "cell_tls")
    _el(desc, "type", "TCPv4")
    _el(_el(desc, "listening_ports"), "port", str(port if role == "SERVER" else 0))
    _el(desc, "enable_tcp_nodelay", "true")
    tls = _el(desc, "tls")
    _el(tls, "private_key_file", str(files["key"]))
    _el(tls, "cert_chain_file", str(files["cert"]))
    _el(tls, "verify_file", str(files["ca"]))
    mode = _el(tls, "verify_mode")
    for v in ("VERIFY_PEER", "VERIFY_FAIL_IF_NO_PEER_CERT"):
        _el(mode, "verify", v)
    options = _el(tls, "options")
    for o in TLS_OPTIONS:
        _el(options, "option", o)
    rtps = profiles.find(f"{{{_NS}}}participant").find(f"{{{_NS}}}rtps")
    if role == "SERVER":
        rtps.insert(0, ET.Element(f"{{{_NS}}}prefix"))
        rtps[0].text = SERVER_PREFIX
    _el(_el(rtps, "userTransports"), "transport_id", "cell_tls")
    _el(rtps, "useBuiltinTransports", "false")
    builtin = _child(rtps, "builtin")
    discovery = _child(builtin, "discovery_config")
    protocol = ET.Element(f"{{{_NS}}}discoveryProtocol")
    protocol.text = role
    discovery.insert(0, protocol)
    if role == "SERVER":
        _tcp_locator(_el(builtin, "metatrafficUnicastLocatorList"), address, port)
    else:
        server = _el(_el(discovery, "discoveryServersList"), "RemoteServer", prefix=SERVER_PREFIX)
        _tcp_locator(_el(server, "metatrafficUnicastLocatorList"), address, port)
    ET.indent(root)
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def configure(env: MutableMapping[str, str], identity: str, role: str | None = None,
              base: Path | None = None, into: Path | None = None) -> dict | None:
    """Secure mode for this process if ``env`` names a key directory (``IMPEDANCE_CELL_KEYS``): the identity
    (``IMPEDANCE_CELL_IDENTITY`` or ``identity``) checked, its profile (``role``: default SUPER_CLIENT for the
    :data:`OBSERVERS`, CLIENT for the rest) and OpenSSL configuration written to
    a private directory removed at exit (or ``into``, kept), and ``env`` pointed at them (the profile
    replaces any other; the automatic discovery range and any other discovery server are left to the profile).
    Before rclpy.init. Returns what was set up (paths and address; nothing secret), None when not in secure mode.
    Raises ConfigError naming a bad file or variable.
    """
    directory = env.get(KEYS_VAR, "")
    if not directory:
        return None
    name = env.get(IDENTITY_VAR) or identity
    role = role or ("SUPER_CLIENT" if name in OBSERVERS else "CLIENT")
    files = check_identity(directory, name)
    address, port = discovery_address(env)
    if into is None:  # the process's own: removed at its exit
        private = Path(tempfile.mkdtemp(prefix=f"impedance_cell-secure-{name}-"))  # 0700
        atexit.register(shutil.rmtree, private, True)
    else:  # kept, for processes started later (keys env: an operator's shell)
        private = Path(into)
        private.mkdir(mode=0o700, parents=True, exist_ok=True)
    profile = private / "fastdds_profiles.xml"
    profile.write_text(profile_xml(files, role, address, port, base))
    conf = private / "openssl.cnf"
    conf.write_text(OPENSSL_CONF)
    env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(profile)
    env.pop("FASTDDS_DEFAULT_PROFILES_FILE", None)
    env["OPENSSL_CONF"] = str(conf)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SYSTEM_DEFAULT"  # the profile's discovery, not rmw's
    for var in ("ROS_DISCOVERY_SERVER", "ROS_STATIC_PEERS", "FASTDDS_BUILTIN_TRANSPORTS", "ROS_LOCALHOST_ONLY"):
        env.pop(var, None)
    return {"identity": name, "certificate": str(files["cert"]), "role": role, "discovery": f"{address}:{port}",
            "profile": str(profile)}
