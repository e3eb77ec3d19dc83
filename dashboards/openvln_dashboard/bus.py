"""What the dashboard knows of the stack, fed by Zenoh: it subscribes and queries, and never
puts, declares a queryable or a liveliness token, so it changes nothing on the bus.

Zenoh's callbacks only update this state under a lock; the drawing loop reads it."""

import json
import os
import sys
import threading
import time
from dataclasses import dataclass, field

import cbor2
import zenoh

POSES = "openvln/poses/*"
EPISODES = "openvln/episodes/*"  # puts at an episode's start and end; also a queryable
CAMERAS = "openvln/cameras/*"
RESULTS = "openvln/results/**"
TABLES = "openvln/metrics/*/table"
COUNTERS = "openvln/metrics/*/counters"
CURVES = "openvln/metrics/curves/*"
ALIVE = "openvln/alive/**"
STATUS = "openvln/*/*/status"
TRAIL_POINTS = 2000


def log(msg):
    print(f"openvln-dashboard: {msg}", file=sys.stderr, flush=True)


def session_config(connect, env=os.environ):
    """A client session of `connect`, logged in and on TLS as the Rust services are, from the
    same environment: OPENVLN_BUS__USER with OPENVLN_BUS_PASSWORD or OPENVLN_BUS__PASSWORD_FILE,
    and OPENVLN_BUS__TLS__{ROOT_CA,CERTIFICATE,PRIVATE_KEY,MUTUAL} (see deploy/acl.toml)."""
    config = zenoh.Config()
    config.insert_json5("mode", '"client"')
    config.insert_json5("connect/endpoints", json.dumps(connect))
    config.insert_json5("scouting/multicast/enabled", "false")
    user = env.get("OPENVLN_BUS__USER")
    if user:
        password = env.get("OPENVLN_BUS_PASSWORD")
        if password is None:
            path = env.get("OPENVLN_BUS__PASSWORD_FILE")
            if not path:
                raise SystemExit(f"openvln-dashboard: user {user} has no password: set "
                                 "OPENVLN_BUS_PASSWORD or OPENVLN_BUS__PASSWORD_FILE")
            with open(path, encoding="utf-8") as f:
                password = f.readline().strip()
        config.insert_json5("transport/auth/usrpwd/user", json.dumps(user))
        config.insert_json5("transport/auth/usrpwd/password", json.dumps(password))
    tls = {"ROOT_CA": "root_ca_certificate", "CERTIFICATE": "connect_certificate",
           "PRIVATE_KEY": "connect_private_key"}
    for name, key in tls.items():
        path = env.get(f"OPENVLN_BUS__TLS__{name}")
        if path:
            config.insert_json5(f"transport/link/tls/{key}", json.dumps(path))
    if env.get("OPENVLN_BUS__TLS__MUTUAL", "").lower() == "true":
        config.insert_json5("transport/link/tls/enable_mtls", "true")
    return config


@dataclass
class Uav:
    """One simulator worker's UAV as the live poses tell it."""

    worker: str
    episode_id: str = ""
    scene: int = 0
    step: int = 0
    pose: dict = field(default_factory=dict)
    waypoint: dict | None = None
    candidates: list = field(default_factory=list)
    hint: str | None = None
    distance: float = 0.0
    trail: list = field(default_factory=list)


class BusState:
    """Everything drawn, with a version counter per part so the drawing loop redraws only what
    changed."""

    def __init__(self, session):
        self.session = session
        self.lock = threading.Lock()
        self.uavs = {}
        self.episodes = {}  # worker -> LiveEpisode
        self.frames = {}  # worker -> LiveFrames
        self.scenes = {}  # scene id -> SceneGeometry (None while asked)
        self.tables = {}  # run -> [TableRow]
        self.counters = {}  # run -> RunCounters
        self.curves = {}  # run -> [CurvePoint]
        self.services = []  # (key, status dict or None)
        self.versions = {}
        self.undecodable = 0
        self.subs = [
            session.declare_subscriber(POSES, self._pose),
            session.declare_subscriber(EPISODES, self._episode),
            session.declare_subscriber(CAMERAS, self._frames),
            session.declare_subscriber(RESULTS, self._result),
        ]

    def bump(self, part):
        self.versions[part] = self.versions.get(part, 0) + 1

    def version(self, part):
        with self.lock:
            return self.versions.get(part, 0)

    def _decode(self, sample, cbor=False):
        try:
            data = sample.payload.to_bytes()
            return cbor2.loads(data) if cbor else json.loads(data)
        except Exception as e:  # a malformed message is counted and skipped, never fatal
            with self.lock:
                self.undecodable += 1
            log(f"undecodable message on {sample.key_expr}: {e}")
            return None

    def _pose(self, sample):
        p = self._decode(sample)
        if not isinstance(p, dict) or "worker" not in p or "pose" not in p:
            return
        with self.lock:
            u = self.uavs.setdefault(p["worker"], Uav(worker=p["worker"]))
            if u.episode_id != p.get("episode_id"):
                u.trail = []
            u.episode_id = p.get("episode_id", "")
            u.scene = int(p.get("scene", 0))
            u.step = int(p.get("step", 0))
            u.pose = p["pose"]
            u.waypoint = p.get("waypoint")
            u.candidates = p.get("candidates") or []
            u.hint = p.get("hint")
            u.distance = float(p.get("distance_to_target", 0.0))
            u.trail = (u.trail + [list(p["pose"]["position"])])[-TRAIL_POINTS:]
            self.bump("uavs")
            self._want_scene(u.scene)

    def _episode(self, sample):
        e = self._decode(sample)
        if not isinstance(e, dict) or "worker" not in e:
            return
        with self.lock:
            self.episodes[e["worker"]] = e
            self.bump("episodes")
            self._want_scene(int(e.get("scene", 0)))

    def _frames(self, sample):
        f = self._decode(sample, cbor=True)
        if not isinstance(f, dict) or "worker" not in f:
            return
        with self.lock:
            self.frames[f["worker"]] = f
            self.bump("frames")

    def _result(self, sample):
        r = self._decode(sample)
        if not isinstance(r, dict) or "result" not in r:
            return
        with self.lock:
            u = self.uavs.get(r.get("worker"))
            # The exact flown path replaces the sampled trail once the episode is in.
            if u is not None and u.episode_id == r["result"].get("episode_id"):
                u.trail = [list(p) for p in r["result"].get("trajectory", [])]
                self.bump("uavs")

    def _want_scene(self, scene):
        """Asks for a scene's geometry once (lock held); the reply comes on another thread."""
        if scene in self.scenes:
            return
        self.scenes[scene] = None
        threading.Thread(target=self._ask_scene, args=(scene,), daemon=True).start()

    def _ask_scene(self, scene):
        geometry = None
        for _ in range(10):
            replies = self._get_json(f"openvln/scene/{scene}", payload=b"{}", timeout=10.0)
            geometry = next((g for _, g in replies if isinstance(g, dict)), None)
            if geometry is not None:
                break
            time.sleep(1.0)
        with self.lock:
            if geometry is None:
                log(f"no simulator answered openvln/scene/{scene}; asking again later")
                del self.scenes[scene]
            else:
                self.scenes[scene] = geometry
                self.bump("scenes")

    def poll(self):
        """Asks the metrics service and the services' liveliness and status (every second or
        so, from the drawing loop's helper thread)."""
        tables, counters, curves = {}, {}, {}
        for selector, into in [(TABLES, tables), (COUNTERS, counters), (CURVES, curves)]:
            for key, value in self._get_json(selector):
                run = key.split("/")[-1] if selector == CURVES else key.split("/")[2]
                into[run] = value
        # Episodes that started before this dashboard did: asked of their workers.
        with self.lock:
            unknown = [w for w, u in self.uavs.items()
                       if self.episodes.get(w, {}).get("episode_id") != u.episode_id]
        for w in unknown:
            for key, value in self._get_json(f"openvln/episodes/{w}", payload=b"{}"):
                if isinstance(value, dict) and "worker" in value:
                    with self.lock:
                        if self.episodes.get(w, {}).get("episode_id") != value.get("episode_id"):
                            self.episodes[w] = value
                            self.bump("episodes")
                            self.bump("uavs")
        alive = []
        try:
            for reply in self.session.liveliness().get(ALIVE, timeout=1.0):
                if reply.ok is not None:
                    alive.append(str(reply.ok.key_expr))
        except zenoh.ZError as e:
            log(f"liveliness: {e}")
        status = {}
        for key, value in self._get_json(STATUS):
            parts = key.split("/")
            status[f"{parts[1]}/{parts[2]}"] = value
        services = []
        for token in sorted(alive):
            _, _, service, ident = token.split("/", 3)
            services.append((f"{service}/{ident}", status.get(f"{service}/{ident}")))
        with self.lock:
            for name, new in [("tables", tables), ("counters", counters), ("curves", curves)]:
                if getattr(self, name) != new:
                    setattr(self, name, new)
                    self.bump(name)
            if self.services != services:
                self.services = services
                self.bump("services")

    def _get_json(self, selector, payload=None, timeout=1.0):
        """(key, decoded JSON) of every reply to `selector` (undecodable ones are counted)."""
        out = []
        extra = {} if payload is None else {
            "payload": payload, "encoding": zenoh.Encoding.APPLICATION_JSON}
        try:
            for reply in self.session.get(selector, timeout=timeout, **extra):
                if reply.ok is None:
                    continue
                try:
                    out.append((str(reply.ok.key_expr), json.loads(reply.ok.payload.to_bytes())))
                except ValueError:
                    with self.lock:
                        self.undecodable += 1
        except zenoh.ZError as e:
            log(f"{selector}: {e}")
        return out

    def close(self):
        for s in self.subs:
            s.undeclare()
