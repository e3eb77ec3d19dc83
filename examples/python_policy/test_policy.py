#!/usr/bin/env python3
"""Self-test of policy.py: run it with the venv's python (scripts/install-python prints the venv):

    "$(scripts/install-python)/bin/python" examples/python_policy/test_policy.py

It opens a peer session listening on a free loopback port, starts policy.py as a client of it,
sends one valid ActRequest and three it must refuse (garbage bytes, the wrong encoding, no
payload), checks the replies and the status counters, then stops policy.py with SIGTERM and
checks that it exits 0. policy.py is killed on every path; every wait is bounded.
"""

import json
import os
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import time

import cbor2
import zenoh

HERE = os.path.dirname(os.path.abspath(__file__))
ACT_KEY = "openvln/policy/act"
FIXED = {"forward": 5.0, "left": 0.0, "up": 1.0, "yaw_change": 0.0, "stop": False}
CBOR = zenoh.Encoding.APPLICATION_CBOR


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def act_request():
    """An ActRequest as the Rust simulator sends it (serde + ciborium): 2x2 cameras."""
    w, h = 2, 2
    pose = {"position": [0.0, 0.0, 1.0], "roll": 0.0, "pitch": 0.0, "yaw": 0.5}
    frames = [
        {
            "view": view,
            "width": w,
            "height": h,
            "rgb": bytes(range(w * h * 3)),
            "depth": struct.pack(f"<{w * h}f", 1.5, 2.5, 100.0, 7.25),
        }
        for view in ["front", "left", "right", "rear", "down"]
    ]
    return {
        "worker": "w0",
        "episode_id": "ep-1",
        "start": {
            "episode_id": "ep-1",
            "scene": 3,
            "instruction": "fly to the red car",
            "start": pose,
            "level": "L1",
            "seed": 7,
        },
        "observation": {
            "step": 0,
            "state": {
                "pose": pose,
                "linear_velocity": [0.0, 0.0, 0.0],
                "angular_velocity": [0.0, 0.0, 0.0],
                "collided": False,
            },
            "frames": frames,
            "instruction": "fly to the red car",
            "hint": "take_off",
        },
    }


def get_one(session, key, **kw):
    """The one OK reply to a get on `key`, or None (no reply within 3 s)."""
    replies = [r for r in session.get(key, timeout=3.0, **kw)]
    oks = [r.ok for r in replies if r.ok is not None]
    assert len(oks) <= 1, f"{len(oks)} replies on {key}"
    return oks[0] if oks else None


def act(session, **kw):
    sample = get_one(session, ACT_KEY, **kw)
    assert sample is not None, "no reply from policy.py"
    assert str(sample.encoding).split(";")[0] == "application/cbor", str(sample.encoding)
    return cbor2.loads(sample.payload.to_bytes())


def status(session):
    sample = get_one(session, "openvln/policy/pytest/status")
    if sample is None:
        return None
    assert str(sample.encoding) == "application/json", str(sample.encoding)
    return json.loads(sample.payload.to_string())


def main():
    port = free_port()
    config = zenoh.Config()
    config.insert_json5("mode", '"peer"')
    config.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    config.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(config)
    log = tempfile.TemporaryFile(mode="w+")
    proc = subprocess.Popen(
        [sys.executable, os.path.join(HERE, "policy.py"),
         "--connect", f"tcp/127.0.0.1:{port}", "--id", "pytest"],
        stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
    )

    def output():
        log.seek(0)
        return log.read()

    try:
        # Up once its status answers (its queryables are declared before the loop starts).
        deadline = time.monotonic() + 30
        first = None
        while first is None:
            assert proc.poll() is None, f"policy.py exited with {proc.returncode}:\n{output()}"
            assert time.monotonic() < deadline, f"policy.py not up within 30 s:\n{output()}"
            first = status(session)
            if first is None:
                time.sleep(0.1)
        assert first["service"] == "policy" and first["id"] == "pytest", first
        assert first["counters"]["requests"] == 0 and first["rejects"][ACT_KEY] == 0, first

        reply = act(session, payload=cbor2.dumps(act_request()), encoding=CBOR)
        assert reply == {"action": FIXED, "version": 0}, reply

        refused = [
            act(session, payload=b"\xff\x00 not cbor", encoding=CBOR),
            act(session, payload=cbor2.dumps(act_request()), encoding=zenoh.Encoding.TEXT_PLAIN),
            act(session),
        ]
        for r in refused:
            assert "action" not in r and r["version"] == 0 and r["error"], r
        assert refused[0]["error"].startswith("not CBOR"), refused[0]
        assert "expected encoding application/cbor" in refused[1]["error"], refused[1]
        assert refused[2]["error"].startswith("no payload"), refused[2]

        st = status(session)
        assert st is not None, "status stopped answering"
        assert st["counters"] == {"requests": 1, "episodes": 1}, st
        assert st["rejects"] == {ACT_KEY: 3}, st
        assert st["version"] == "python-example" and st["detail"]["policy"] == "fixed", st
        assert st["uptime_s"] > 0, st

        # The liveliness token is there while it runs.
        alive = [r.ok for r in session.liveliness().get("openvln/alive/policy/*", timeout=3.0)
                 if r.ok is not None]
        assert [str(s.key_expr) for s in alive] == ["openvln/alive/policy/pytest"], alive

        proc.send_signal(signal.SIGTERM)
        try:
            code = proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"policy.py did not stop within 15 s of SIGTERM:\n{output()}")
        assert code == 0, f"policy.py exited with {code} on SIGTERM:\n{output()}"
    except BaseException:
        print(output(), file=sys.stderr)
        raise
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        session.close()
        log.close()
    print("test_policy.py: 1 passed, 0 failed")


if __name__ == "__main__":
    main()
