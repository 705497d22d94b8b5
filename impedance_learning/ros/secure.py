"""Secure mode: every participant of the cell on Fast DDS's TCPv4 transport with TLS and mutual
authentication, from a key directory made by ``impedance_cell keys init`` (cell/keys.py).

A key directory holds the cell's certificate authority, ``ca.pem`` (and ``ca.key``, needed only to sign
new identities), and for each identity NAME a certificate ``NAME.pem`` (CN=NAME, signed by the CA) and
its private key ``NAME.key``, all owner-only.
"""

from __future__ import annotations

import os
import ssl
from pathlib import Path

from impedance_learning.core.errors import ConfigError
from impedance_learning.executables import NODES

CA_CERT = "ca.pem"
CA_KEY = "ca.key"
OPERATOR = "operator"  # an operator's tools (ros2 topic list/echo, param get)
ORCHESTRATOR = "impedance_cell"  # the orchestrator's probe node
# the identities ``keys init`` makes: each node of the cell by its default name, the orchestrator, an operator
IDENTITIES = tuple(node for _, node in NODES.values()) + (ORCHESTRATOR, OPERATOR)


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
