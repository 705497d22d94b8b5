"""cell/keys.py, ``impedance_cell keys``: a CA and an identity per participant, owner-only, never overwritten."""

import stat

import pytest

import support

from impedance_learning.cell import keys
from impedance_learning.core.errors import ConfigError
from impedance_learning.ros.secure import CA_CERT, CA_KEY, IDENTITIES, certificate, check_identity, private_key


@pytest.fixture(scope="module")
def key_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("keys") / "cell"
    keys.init(d)
    return d


def test_init_makes_the_ca_and_every_identity_owner_only(key_dir):
    """ca.pem, ca.key and NAME.pem, NAME.key for each node, the orchestrator, its discovery server and the
    operator, and a study's Dask scheduler, workers and client; the directory 0700 and every file 0600."""
    names = {f.name for f in key_dir.iterdir()}
    assert names == {CA_CERT, CA_KEY} | {f(n) for n in IDENTITIES for f in (certificate, private_key)}
    assert set(IDENTITIES) == {"sim", "controller", "learner", "env_id", "recorder", "impedance_cell", "discovery",
                               "operator", "view", "study-scheduler", "study-worker", "study-client"}
    assert stat.S_IMODE(key_dir.stat().st_mode) == 0o700
    assert {stat.S_IMODE(f.stat().st_mode) for f in key_dir.iterdir()} == {0o600}


def test_every_identity_is_signed_by_the_ca(key_dir):
    """Each certificate passes check_identity (its key, the CA's signature, valid now)."""
    for name in IDENTITIES:
        check_identity(key_dir, name)


def test_an_existing_directory_is_never_overwritten(key_dir, tmp_path):
    """keys init of an existing directory (even an empty one) is refused, and nothing in it changes."""
    before = {f.name: f.read_bytes() for f in key_dir.iterdir()}
    with pytest.raises(ConfigError, match="exists: not overwritten"):
        keys.init(key_dir)
    assert {f.name: f.read_bytes() for f in key_dir.iterdir()} == before
    (tmp_path / "empty").mkdir()
    with pytest.raises(ConfigError, match="exists"):
        keys.init(tmp_path / "empty")


def test_add_signs_one_more_and_refuses_an_existing_name(key_dir):
    """keys add NAME: NAME.pem and NAME.key, 0600, signed by the same CA; the same NAME again is refused."""
    assert keys.add(key_dir, "tool2") == ["tool2.key", "tool2.pem"]
    check_identity(key_dir, "tool2")
    assert stat.S_IMODE((key_dir / "tool2.key").stat().st_mode) == 0o600
    old = (key_dir / "tool2.key").read_bytes()
    with pytest.raises(ConfigError, match="tool2 exists"):
        keys.add(key_dir, "tool2")
    assert (key_dir / "tool2.key").read_bytes() == old
    with pytest.raises(ConfigError, match="NAME"):
        keys.add(key_dir, "../escape")


def test_the_command_exits_2_on_a_refusal(key_dir):
    """impedance_cell keys init DIR on an existing DIR: exit code 2, one line naming it."""
    out = support.cli("keys", "init", key_dir)
    assert out.returncode == 2 and str(key_dir) in out.stderr and len(out.stderr.strip().splitlines()) == 1


def test_env_writes_the_operators_profile_and_prints_what_selects_it(key_dir, tmp_path):
    """keys env: the operator's profile (SUPER_CLIENT, TLS with operator.pem) and OpenSSL configuration in
    --out, and the export lines of a shell; no key material in either file."""
    lines = keys.shell_env(key_dir, tmp_path / "op", discovery="10.0.0.1:47301")
    exports = dict(line[len("export "):].split("=", 1) for line in lines if line.startswith("export "))
    profile = (tmp_path / "op" / "fastdds_profiles.xml").read_text()
    assert exports["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(tmp_path / "op" / "fastdds_profiles.xml")
    assert "<discoveryProtocol>SUPER_CLIENT</discoveryProtocol>" in profile and "operator.pem" in profile
    assert "<address>10.0.0.1</address>" in profile and "<physical_port>47301</physical_port>" in profile
    assert "VerifyMode = Peer,Request,Require" in (tmp_path / "op" / "openssl.cnf").read_text()
    assert "PRIVATE KEY" not in profile
