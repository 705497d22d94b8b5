"""ros/secure.py: a key directory's identity checked before Fast DDS is given it."""

import shutil
import subprocess

import pytest

from impedance_learning.cell import keys
from impedance_learning.core.errors import ConfigError
from impedance_learning.ros.secure import check_identity


@pytest.fixture(scope="module")
def dirs(tmp_path_factory):
    root = tmp_path_factory.mktemp("secure")
    keys.init(root / "cell")
    keys.init(root / "other")
    return root / "cell", root / "other"


def expired(directory, name):
    """NAME.pem in ``directory`` signed by its CA, with its validity over a day ago (openssl -days -1)."""
    subprocess.run(["openssl", "req", "-new", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes",
                    "-keyout", f"{name}.key", "-out", f"{name}.csr", "-subj", f"/CN={name}"], cwd=directory, check=True,
                   capture_output=True)
    subprocess.run(["openssl", "x509", "-req", "-in", f"{name}.csr", "-CA", "ca.pem", "-CAkey", "ca.key",
                    "-set_serial", "9", "-days", "-1", "-out", f"{name}.pem"], cwd=directory, check=True,
                   capture_output=True)


def test_a_good_identity_passes(dirs):
    files = check_identity(dirs[0], "sim")
    assert {k: p.name for k, p in files.items()} == {"ca": "ca.pem", "cert": "sim.pem", "key": "sim.key"}


@pytest.mark.parametrize("case, file, words", [
    ("missing", "nobody.pem", "cannot be read"),
    ("unreadable", "sim.key", "not a PEM file"),
    ("wrong_key", "controller.key", "not the private key of controller.pem"),
    ("other_ca", "stranger.pem", "unable to get local issuer certificate"),
    ("expired", "old.pem", "certificate has expired"),
])
def test_a_bad_identity_is_refused_naming_its_file(dirs, tmp_path, case, file, words):
    """A missing certificate, a key that is not PEM, a key of another certificate, a certificate of another
    CA, an expired one: ConfigError naming the file and what is wrong with it."""
    d = tmp_path / "k"
    shutil.copytree(dirs[0], d)
    name = {"missing": "nobody", "unreadable": "sim", "wrong_key": "controller", "other_ca": "stranger",
            "expired": "old"}[case]
    if case == "unreadable":
        (d / "sim.key").write_text("garbage\n")
    elif case == "wrong_key":
        shutil.copy(d / "sim.key", d / "controller.key")
    elif case == "other_ca":
        shutil.copy(dirs[1] / "sim.pem", d / "stranger.pem")
        shutil.copy(dirs[1] / "sim.key", d / "stranger.key")
    elif case == "expired":
        expired(d, "old")
    with pytest.raises(ConfigError) as err:
        check_identity(d, name)
    assert str(err.value).startswith(str(d / file)) and words in str(err.value), str(err.value)
