"""TLS (CA made here by openssl), user/password authentication and the router's access control."""
import contextlib
import os
import shutil
import signal
import subprocess
import time
from importlib import resources

import numpy as np
import pytest
from support.procs import ProcessGroup, free_port

from snakevhc.app.link import wire
from snakevhc.app.link.zenoh.session import PASSWORD_ENV, SessionError, open_session

USERS = {"plant": "plant-pw-1", "controller": "ctl-pw-2", "observer": "obs-pw-3"}

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="needs the openssl command")


def _openssl(*args, cwd):
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True)


@pytest.fixture(scope="module")
def secure_dir(tmp_path_factory):
    """A CA, a server certificate for 127.0.0.1/localhost, users.txt and the shipped router config."""
    d = tmp_path_factory.mktemp("zsec")
    c = d / "certs"
    c.mkdir()
    _openssl("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", "ca.key", "-out", "ca.pem", "-days", "2",
             "-subj", "/CN=snakevhc test CA", cwd=c)
    _openssl("req", "-newkey", "rsa:2048", "-nodes", "-keyout", "server.key", "-out", "server.csr",
             "-subj", "/CN=localhost", cwd=c)
    (c / "ext.cnf").write_text("subjectAltName=IP:127.0.0.1,DNS:localhost\nbasicConstraints=CA:FALSE\n"
                               "extendedKeyUsage=serverAuth\n")
    _openssl("x509", "-req", "-in", "server.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial",
             "-out", "server.pem", "-days", "2", "-extfile", "ext.cnf", cwd=c)
    (d / "users.txt").write_text("".join(f"{u}:{p}\n" for u, p in USERS.items()))
    cfg = resources.files("snakevhc.static.zenoh") / "router-secure.json5"
    (d / "router-secure.json5").write_text(cfg.read_text())
    return d


@contextlib.contextmanager
def secure_router(d):
    port = free_port()
    ep = f"tls/127.0.0.1:{port}"
    group = ProcessGroup(d, tail=2000, suffix=f"-{port}")

    def spawn(name, *args, user=None):
        env = dict(os.environ)
        if user:
            env[PASSWORD_ENV] = USERS[user]
            args = (*args, "--user", user)
        return group.spawn(name, *args, env=env)

    try:
        spawn("router", "router", "--zenoh-config", "router-secure.json5", "--listen", ep)
        _wait_open(d, ep)
        yield ep, spawn
    finally:
        group.close()


def client(d, ep, user=None, password=None, ca=True):
    tls = {"root_ca_certificate": str(d / "certs" / "ca.pem")} if ca else None
    if user and password is None:
        password = USERS[user]
    return open_session("client", connect=[ep], tls=tls, user=user, password=password)


def _wait_open(d, ep, timeout=30):
    t0 = time.time()
    while True:
        try:
            client(d, ep, "observer").close()
            return
        except SessionError:
            if time.time() - t0 > timeout:
                raise
            time.sleep(0.2)


def test_tls_and_user_password_keep_strangers_out(secure_dir):
    d = secure_dir
    with secure_router(d) as (ep, spawn):
        client(d, ep, "observer").close()  # the right CA and credentials get in
        with pytest.raises(SessionError):
            client(d, ep)  # no credentials
        with pytest.raises(SessionError):
            client(d, ep, "controller", "wrong password")
        with pytest.raises(SessionError):
            client(d, ep, "observer", ca=False)  # cannot verify the server without the CA
        with pytest.raises(SessionError):
            open_session("client", connect=[ep.replace("tls/", "tcp/")], user="observer", password=USERS["observer"])


def test_only_the_controller_identity_can_drive_the_robot(secure_dir):
    d = secure_dir
    with secure_router(d) as (ep, spawn):
        common = ("--connect", ep, "--mode", "client", "--tls-root-ca", "certs/ca.pem")
        plant = spawn("plant", "plant", "paper-circle", "--duration", "60", "--record", "plant.npz", *common,
                      user="plant")
        k = wire.keys()
        obs = client(d, ep, "observer")
        try:
            states = []
            obs.declare_subscriber(k.state, lambda s: states.append(wire.decode_state(s.payload.to_bytes())))
            t0 = time.time()
            while not states and time.time() - t0 < 60:
                time.sleep(0.05)
            assert states, "the observer may read the robot's state"
            # an authenticated but unauthorised user tries to drive: valid, fresh commands at full torque
            evil = 424242
            for i in range(300):
                obs.put(k.cmd, wire.encode_cmd(wire.CmdMsg(i + 1, states[-1].seq, 0.0, np.full(9, 15.0), epoch=evil)))
                time.sleep(0.005)
            assert states[-1].t == 0.0, "the robot moved on an unauthorised command"
            ctl = spawn("controller", "controller", "paper-circle", *common, user="controller")
            t0 = time.time()
            while (not states or states[-1].t < 2.0) and time.time() - t0 < 60:
                obs.put(k.cmd, wire.encode_cmd(wire.CmdMsg(10**6 + len(states), states[-1].seq, 0.0,
                                                           np.full(9, 15.0), epoch=evil)))
                time.sleep(0.01)
            assert states[-1].t >= 2.0, "the authorised controller drives the robot"
        finally:
            obs.close()
        plant.send_signal(signal.SIGTERM)
        plant.wait(20)
        ctl.send_signal(signal.SIGTERM)
        ctl.wait(20)
    rec = np.load(d / "plant.npz")
    assert len(rec["t"]) >= 2000
    assert not np.any(rec["cmd_epoch"] == evil)
    assert np.mean(rec["u_norm"] > 0) > 0.9 and np.max(np.abs(rec["u"])) < 15.0
    assert set(np.unique(rec["cmd_epoch"])) - {0} and len(set(np.unique(rec["cmd_epoch"])) - {0}) == 1
