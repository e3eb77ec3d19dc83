#!/usr/bin/env python3
"""An openvln policy service in Python: copy this file and put your model in `Policy.act`.

It speaks the same wire contract as the Rust policy service (schemas/src/wire.rs), so the
simulator workers cannot tell them apart:

- liveliness token  openvln/alive/policy/{id}
- status queryable  openvln/policy/{id}/status   JSON (application/json)
- act queryable     openvln/policy/act           query payload: an ActRequest, reply: an ActReply,
                                                 both CBOR (application/cbor)

CBOR as the Rust side writes it (serde + ciborium): a struct is a map keyed by field names, an
enum variant a string ("front", "cruise", "L1"), an Option that is None either absent (fields
marked skip_serializing_if) or null; camera `rgb` is a byte string of width*height*3 sRGB bytes,
`depth` a byte string of width*height little-endian float32 metres.

    ActRequest  {worker: str, episode_id: str, start?: EpisodeStart, observation: Observation}
    EpisodeStart{episode_id, scene, instruction, start: Pose, level: "L1"|"L2"|"L3", seed}
    Observation {step, state: {pose, linear_velocity, angular_velocity, collided},
                 frames: [CameraFrame], instruction: str, hint: str | None}
    CameraFrame {view: "front"|"left"|"right"|"rear"|"down", width, height, rgb, depth}
    ActReply    {action?: {forward, left, up, yaw_change, stop}, log_prob?: float,
                 version: int, error?: str}

The policy here is the paper's "Fixed" baseline, exactly what the Rust `FixedPolicy` does: 5 m
forward and 1 m up every step, never STOP, version 0, no log_prob. An evaluation through this
service therefore gives the same results as the in-process `--policy fixed`.

A query that cannot be served (no payload, wrong encoding, not CBOR, not an ActRequest) is
answered with an ActReply carrying only `error`, counted under `rejects` in the status, and the
service goes on. SIGINT or SIGTERM closes it cleanly.

    python policy.py --connect tcp/127.0.0.1:7447 --id py1
"""

import argparse
import array
import json
import signal
import struct
import sys
import threading
import time

import cbor2
import zenoh

ACT_KEY = "openvln/policy/act"
VERSION = "python-example"
# Payloads over this are refused before decoding (the Rust services' codec::MAX_PAYLOAD_BYTES).
MAX_PAYLOAD_BYTES = 64 << 20
CBOR = "application/cbor"


def log(msg):
    print(f"policy.py: {msg}", file=sys.stderr, flush=True)


class Reject(Exception):
    """A query this service will not act on; the message becomes the reply's `error`."""


def check_name(what, name):
    """The platform's rule for ids that go into keys (schemas/src/name.rs)."""
    ok = (
        0 < len(name) <= 128
        and all(c.isascii() and (c.isalnum() or c in "-_.") for c in name)
        and not name.startswith((".", "-"))
    )
    if not ok:
        raise ValueError(f"{what} {name!r}: use 1-128 ASCII letters, digits, '-', '_', '.', "
                         "not starting with '.' or '-'")
    return name


def decode_request(query):
    """The ActRequest in `query`, as a dict; raises Reject when there is none."""
    payload = query.payload
    if payload is None:
        raise Reject("no payload: expected an ActRequest in application/cbor")
    encoding = str(query.encoding) if query.encoding is not None else ""
    if encoding.split(";")[0] != CBOR:
        raise Reject(f"expected encoding {CBOR}, got '{encoding}'")
    data = payload.to_bytes()
    if len(data) > MAX_PAYLOAD_BYTES:
        raise Reject(f"{len(data)} bytes, over the limit of {MAX_PAYLOAD_BYTES}")
    try:
        request = cbor2.loads(data)
    except Exception as e:  # cbor2 raises several types for broken input
        raise Reject(f"not CBOR: {e}") from None
    if not isinstance(request, dict):
        raise Reject(f"not an ActRequest: a CBOR {type(request).__name__}, not a map")
    for field, kind in [("worker", str), ("episode_id", str), ("observation", dict)]:
        if not isinstance(request.get(field), kind):
            raise Reject(f"not an ActRequest: field '{field}' missing or not a {kind.__name__}")
    observation = request["observation"]
    if not isinstance(observation.get("frames"), list):
        raise Reject("not an ActRequest: observation.frames missing or not an array")
    return request


def frame_arrays(frame):
    """(rgb, depth) of one CameraFrame: rgb a bytes of height*width*3, depth an array('f') of
    height*width metres, both row-major from the top-left pixel. With numpy / torch:
        rgb = np.frombuffer(frame["rgb"], np.uint8).reshape(h, w, 3)
        depth = np.frombuffer(frame["depth"], "<f4").reshape(h, w)
        torch.from_numpy(depth.copy())
    """
    try:
        width, height = int(frame["width"]), int(frame["height"])
        rgb, depth_bytes = frame["rgb"], frame["depth"]
    except (KeyError, TypeError, ValueError) as e:
        raise Reject(f"bad camera frame: {e!r}") from None
    if not isinstance(rgb, bytes) or len(rgb) != width * height * 3:
        raise Reject(f"camera '{frame.get('view')}': rgb is not {width}x{height}x3 bytes")
    if not isinstance(depth_bytes, bytes) or len(depth_bytes) != width * height * 4:
        raise Reject(f"camera '{frame.get('view')}': depth is not {width}x{height} float32s")
    depth = array.array("f")  # float32 in native byte order...
    depth.frombytes(depth_bytes)
    if sys.byteorder == "big":  # ...and the wire's is little-endian
        depth.byteswap()
    return rgb, depth


class Policy:
    """The Fixed baseline. Put your model here: load weights in __init__, reset per-episode
    state in reset(), decide in act(). act() runs on one thread, one request at a time."""

    name = "fixed"

    def __init__(self):
        self.episodes = {}  # worker -> episode id, for per-episode state (a VLM's history, ...)

    def reset(self, worker, start):
        """The first request of an episode: `start` is its EpisodeStart (instruction, start pose,
        assistance level and the seed a stochastic policy must use)."""
        self.episodes[worker] = start["episode_id"] if isinstance(start, dict) else None

    def act(self, request):
        """The ActReply fields for one ActRequest (without `version`)."""
        observation = request["observation"]
        for frame in observation["frames"]:
            if frame.get("view") == "front":
                rgb, depth = frame_arrays(frame)
                # What a learned policy would feed its network. One pixel can also be read with
                # struct, straight from the wire bytes: the centre pixel's distance in metres.
                nearest = min(depth) if depth else None
                w, h = frame["width"], frame["height"]
                centre = ((h // 2) * w + w // 2) * 4
                ahead = struct.unpack_from("<f", frame["depth"], centre)[0] if depth else None
                _ = (rgb, nearest, ahead, observation["instruction"], observation.get("hint"))
        return {"action": {"forward": 5.0, "left": 0.0, "up": 1.0, "yaw_change": 0.0,
                           "stop": False}}


class Service:
    def __init__(self, session, service_id, policy):
        self.session = session
        self.id = service_id
        self.policy = policy
        self.started = time.monotonic()
        self.lock = threading.Lock()
        self.counters = {"requests": 0, "episodes": 0}
        self.rejects = {ACT_KEY: 0}
        self.status_key = f"openvln/policy/{service_id}/status"
        self.token = session.liveliness().declare_token(f"openvln/alive/policy/{service_id}")
        self.status = session.declare_queryable(self.status_key, self.answer_status)
        # A FIFO channel: the model runs on our own thread, never on zenoh's.
        self.act = session.declare_queryable(ACT_KEY, zenoh.handlers.FifoChannel(256))
        self.thread = threading.Thread(target=self.serve, name="act", daemon=True)
        self.thread.start()

    def answer_status(self, query):
        with self.lock:
            status = {
                "service": "policy",
                "id": self.id,
                "version": VERSION,
                "uptime_s": time.monotonic() - self.started,
                "counters": dict(self.counters),
                "rejects": dict(self.rejects),
                "detail": {"policy": self.policy.name, "language": "python"},
            }
        query.reply(self.status_key, json.dumps(status), encoding=zenoh.Encoding.APPLICATION_JSON)

    def serve(self):
        handler = self.act.handler
        while True:
            try:
                query = handler.recv()
            except zenoh.ZError:  # the queryable was undeclared: shutting down
                return
            try:
                self.answer_act(query)
            except Exception as e:  # a bug in act() must not stop the service
                log(f"act failed: {e!r}")
                self.reply(query, {"version": 0, "error": f"policy failed: {e}"})
            finally:
                query.drop()  # sends the final reply now, not when Python collects `query`

    def answer_act(self, query):
        try:
            request = decode_request(query)
            if request.get("start") is not None:
                self.policy.reset(request["worker"], request["start"])
                with self.lock:
                    self.counters["episodes"] += 1
            reply = self.policy.act(request)
        except Reject as e:
            with self.lock:
                self.rejects[ACT_KEY] += 1
            log(f"rejected a query on {ACT_KEY}: {e}")
            self.reply(query, {"version": 0, "error": str(e)})
            return
        with self.lock:
            self.counters["requests"] += 1
        self.reply(query, {**reply, "version": 0})

    @staticmethod
    def reply(query, act_reply):
        query.reply(ACT_KEY, cbor2.dumps(act_reply), encoding=zenoh.Encoding.APPLICATION_CBOR)

    def close(self):
        self.act.undeclare()  # ends serve()'s recv
        self.thread.join(timeout=10)
        self.status.undeclare()
        self.token.undeclare()


def session_config(connect, listen):
    config = zenoh.Config()
    config.insert_json5("mode", '"client"' if connect else '"peer"')
    if connect:
        config.insert_json5("connect/endpoints", json.dumps(connect))
    config.insert_json5("listen/endpoints", json.dumps(listen))
    config.insert_json5("scouting/multicast/enabled", "false")
    return config


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                        help="router (or peer) to connect to, as a client; repeatable "
                             "(default: tcp/127.0.0.1:7447 unless --listen is given)")
    parser.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                        help="run as a peer listening here instead (no --connect)")
    parser.add_argument("--id", default="python", help="instance id (default: python)")
    args = parser.parse_args()
    try:
        check_name("--id", args.id)
    except ValueError as e:
        parser.error(str(e))
    if not args.connect and not args.listen:
        args.connect = ["tcp/127.0.0.1:7447"]

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())

    zenoh.init_log_from_env_or("error")
    try:
        session = zenoh.open(session_config(args.connect, [] if args.connect else args.listen))
    except zenoh.ZError as e:
        log(f"error: cannot open a zenoh session: {e}")
        return 1
    try:
        service = Service(session, args.id, Policy())
        log(f"serving {ACT_KEY} as policy/{args.id} ({'client of ' + ', '.join(args.connect) if args.connect else 'peer on ' + ', '.join(args.listen)})")
        while not stop.wait(0.2):
            pass
        log("stopping")
        service.close()
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
