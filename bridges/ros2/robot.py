"""A robot on ROS 2 answering gazelab's commands: the robot interface (gazelab's
robots/interface.py) as ROS 2 services of `gazelab_msgs` over rmw_zenoh (docs/ros2.md, "A ROS 2
robot answering gazelab").

The robot is a ROS 2 node, `/gazelab/robot` by default, that serves one service per method of the
robot interface under its namespace: `configure`, `start_action`, `finish_action`, `move_head`,
`get_frame`, `advance`; a simulator also `spawn_object` and `get_landmarks`. gazelab's ROS 2
driver (`--driver ros2`) is a service client of each, `RobotClient` here. `RobotNode` serves any
object with the robot interface's methods as such a node (a Python robot without ROS 2; the tests'
stand-in robot is gazelab's kinematic world behind it).

Services travel as rmw_zenoh's design document says ("Service Clients", "Service Servers"): the
client `get`s the service's key (`<domain>/<service>/<type>/<hash>`, target ALL_COMPLETE) with the
CDR request and the 33-byte attachment (its sequence number, a timestamp, its GID); the server,
a complete queryable on that key, replies with the CDR response and an attachment carrying the
request's sequence number and the client's GID. Each side declares its node's token and one
`SC` or `SS` token per service.

No Zenoh object is made at import: the module is also the pure mapping between gazelab's dicts
(robots/interface.py's TypedDicts) and the services' requests and responses.
"""
from __future__ import annotations

import itertools
import json
import queue
import time
import zlib

import numpy as np

from bridges.ros2 import interfaces as ifc
from bridges.ros2.messages import typestore
from bridges.ros2.rmw_zenoh import CLIENT, SERVICE, Node, attachment, gid, parse_attachment, topic_key

NAMESPACE = "/gazelab/robot"
ROBOT_SERVICES = {"configure": "Configure", "start_action": "StartAction", "finish_action": "FinishAction",
                  "move_head": "MoveHead", "get_frame": "GetFrame", "advance": "Advance"}
SIMULATOR_SERVICES = {"spawn_object": "SpawnObject", "get_landmarks": "GetLandmarks"}
SERVICES = {**ROBOT_SERVICES, **SIMULATOR_SERVICES}


class Ros2RobotError(RuntimeError):
    """The ROS 2 robot did not answer, or answered with an error; says which service and why."""


def srv_type(service: str) -> str:
    return f"{ifc.PACKAGE}/srv/{SERVICES[service]}"


def service_name(namespace: str, service: str) -> str:
    return f"{namespace.rstrip('/')}/{service}"


def service_key(domain: int, namespace: str, service: str) -> str:
    """The Zenoh key a service's queries travel on (rmw_zenoh: as a topic's, with the srv type)."""
    t = srv_type(service)
    return topic_key(domain, service_name(namespace, service), t, ifc.type_hash(t))


def serialize(service: str, side: str, msg) -> bytes:
    return bytes(typestore().serialize_cdr(msg, f"{srv_type(service)}_{side}"))


def deserialize(service: str, side: str, data: bytes):
    return typestore().deserialize_cdr(bytes(data), f"{srv_type(service)}_{side}")


def _new(service: str, side: str, **fields):
    return ifc.new(f"{srv_type(service)}_{side}", **fields)


def _u8(data: bytes) -> np.ndarray:
    return np.frombuffer(bytes(data), dtype=np.uint8)


# -- the requests a client sends for the robot interface's calls -------------------------------
def request(service: str, *args):
    """The request message of one robot call (robots/interface.py's arguments)."""
    if service == "configure":
        trial_id, config = args
        return _new(service, "Request", trial_id=trial_id, config_json=json.dumps(config, sort_keys=True))
    if service == "start_action":
        arm, action, duration, target_xy, landmark = args
        has = target_xy is not None
        x, y = (float(target_xy[0]), float(target_xy[1])) if has else (0.0, 0.0)
        return _new(service, "Request", arm=arm, action=action, duration=float(duration), has_target=has,
                    target_x=x, target_y=y, landmark=landmark or "")
    if service == "finish_action":
        return _new(service, "Request", arm=args[0])
    if service == "move_head":
        return _new(service, "Request", pan=float(args[0]), tilt=float(args[1]))
    if service == "advance":
        return _new(service, "Request", t_end=float(args[0]))
    return _new(service, "Request", t=float(args[0]))      # get_frame, spawn_object, get_landmarks: the time


def call_args(service: str, req) -> tuple:
    """The robot call's arguments from a request (the inverse of `request`)."""
    if service == "configure":
        return req.trial_id, json.loads(req.config_json)
    if service == "start_action":
        target = np.array([req.target_x, req.target_y]) if req.has_target else None
        return req.arm, req.action, req.duration, target, req.landmark or None
    if service == "finish_action":
        return (req.arm,)
    if service == "move_head":
        return req.pan, req.tilt
    if service == "advance":
        return (req.t_end,)
    return (req.t,)


# -- the responses a server sends, and what the client makes of them ----------------------------
def response(service: str, result, error: str = ""):
    """The response message of one call's result (robots/interface.py's return values)."""
    if error:
        return _empty_response(service, error)
    if service == "finish_action":
        r = result
        off = r.get("offset_m")
        return _new(service, "Response", action=r["action"], outcome=r["outcome"], arm_position=r["arm_position"],
                    hand_status=r["hand_status"], has_offset=off is not None,
                    offset_m=float(off) if off is not None else 0.0, landmark=r.get("landmark") or "", error="")
    if service == "get_frame":
        f = result
        img = f.get("image")
        return _new(service, "Response", pan=float(f["pan"]), tilt=float(f["tilt"]), fov_h=float(f["fov"][0]),
                    fov_v=float(f["fov"][1]),
                    detections=[ifc.new(f"{ifc.PACKAGE}/msg/Detection", landmark=d["landmark"], kind=d["kind"],
                                        u=float(d["u"]), v=float(d["v"])) for d in f.get("detections", [])],
                    has_image=img is not None, width=int(img["width"]) if img else 0,
                    height=int(img["height"]) if img else 0, png=_u8(img["data"]) if img else _u8(b""),
                    legend=[ifc.new(f"{ifc.PACKAGE}/msg/LegendEntry", landmark=e["landmark"], kind=e["kind"],
                                    hue=float(e["hue"])) for e in f.get("legend", [])], error="")
    if service == "advance":
        t, events = result
        return _new(service, "Response", time=float(t), error="", events=[
            ifc.new(f"{ifc.PACKAGE}/msg/WorldEvent", t=float(e["t"]), kind=e["kind"], landmark=e["landmark"],
                    container=e.get("container") or "") for e in events])
    if service == "spawn_object":
        return _new(service, "Response", landmark=str(result), error="")
    if service == "get_landmarks":
        return _new(service, "Response", error="", landmarks=[
            ifc.new(f"{ifc.PACKAGE}/msg/Landmark", landmark=lid, kind=kind, x=float(p[0]), y=float(p[1]),
                    z=float(p[2])) for lid, kind, p in result])
    return _new(service, "Response", error="")             # configure, start_action, move_head


def _empty_response(service: str, error: str):
    """A response that carries only an error (every other field at its zero)."""
    T = typestore()
    cls = T.types[f"{srv_type(service)}_Response"]
    zero = {"string": "", "bool": False}
    fields = {}
    for name, desc in T.fielddefs[f"{srv_type(service)}_Response"][1]:
        kind, rest = desc
        if name == "error":
            fields[name] = error
        elif kind.name == "BASE":
            fields[name] = zero.get(rest[0], 0.0 if rest[0].startswith("float") else 0)
        else:                                           # a sequence
            fields[name] = _u8(b"") if rest[0][1] == ("uint8", 0) else []
    return cls(**fields)


def result(service: str, resp):
    """robots/interface.py's return value of a call, from its response."""
    if service == "finish_action":
        return {"action": resp.action, "outcome": resp.outcome, "arm_position": resp.arm_position,
                "hand_status": resp.hand_status, "offset_m": resp.offset_m if resp.has_offset else None,
                "landmark": resp.landmark or None}
    if service == "get_frame":
        f = {"pan": resp.pan, "tilt": resp.tilt, "fov": [resp.fov_h, resp.fov_v]}
        if resp.has_image:
            f["image"] = {"encoding": "png", "width": int(resp.width), "height": int(resp.height),
                          "data": bytes(resp.png)}
            f["legend"] = [{"landmark": e.landmark, "kind": e.kind, "hue": e.hue} for e in resp.legend]
        else:
            f["detections"] = [{"landmark": d.landmark, "kind": d.kind, "u": d.u, "v": d.v} for d in resp.detections]
        return f
    if service == "advance":
        return resp.time, [{"t": e.t, "kind": e.kind, "landmark": e.landmark, "container": e.container or None}
                           for e in resp.events]
    if service == "spawn_object":
        return resp.landmark
    if service == "get_landmarks":
        return [(lm.landmark, lm.kind, np.array([lm.x, lm.y, lm.z])) for lm in resp.landmarks]
    return None


def _session_id(session) -> str:
    return str(session.info.zid())


def _node_id(name: str) -> int:
    return zlib.crc32(name.encode()) & 0xFFFF


# -- the driver's side: a service client per robot call ------------------------------------------
class RobotClient:
    """The robot interface, each call a ROS 2 service call to the robot's node (see the module).

    `session`: a Zenoh session that reaches the robot's (the ROS 2 side's router, or a peer).
    A robot that serves `spawn_object` and `get_landmarks` too is a simulator (`simulated`)."""

    def __init__(self, session, domain: int = 0, namespace: str = NAMESPACE, timeout_s: float = 60.0,
                 node_name: str = "driver", node_namespace: str = "/gazelab"):
        import zenoh
        self._zenoh = zenoh
        self.session, self.domain, self.namespace, self.timeout_s = session, int(domain), namespace, timeout_s
        self.node = Node(self.domain, _session_id(session), _node_id(node_namespace + node_name), node_namespace,
                         node_name)
        self._tokens = [session.liveliness().declare_token(self.node.token())]
        self._keys, self._gids = {}, {}
        for i, service in enumerate(SERVICES, start=1):
            t = srv_type(service)
            token = self.node.entity_token(i, CLIENT, service_name(namespace, service), t, ifc.type_hash(t))
            self._tokens.append(session.liveliness().declare_token(token))
            self._keys[service] = service_key(self.domain, namespace, service)
            self._gids[service] = gid(token)
        self._seq = itertools.count(1)
        self.simulated = all(self.serves(s) for s in SIMULATOR_SERVICES)
        self.t = 0.0

    def serves(self, service: str, timeout_s: float = 2.0) -> bool:
        """Whether a server of `service` is in the graph (its SS token), as `ros2 service list` sees it."""
        name = service_name(self.namespace, service).replace("/", "%")
        sel = f"@ros2_lv/{self.domain}/*/*/*/SS/*/*/*/{name}/**"
        return any(r.ok is not None for r in self.session.liveliness().get(sel, timeout=timeout_s))

    def call(self, service: str, *args):
        seq = next(self._seq)
        payload = serialize(service, "Request", request(service, *args))
        att = attachment(seq, time.time_ns(), self._gids[service])
        name = service_name(self.namespace, service)
        replies = self.session.get(self._keys[service], payload=payload, attachment=att, timeout=self.timeout_s,
                                   target=self._zenoh.QueryTarget.ALL_COMPLETE)
        for reply in replies:
            if reply.ok is None:
                why = reply.err.payload.to_string()
                if why.strip().lower() == "timeout":        # Zenoh's own: no reply came in time
                    break
                raise Ros2RobotError(f"the ROS 2 robot's {name} answered with an error: {why}")
            sample = reply.ok
            r_seq, _, r_gid = parse_attachment(bytes(sample.attachment.to_bytes()) if sample.attachment else b"")
            if r_seq != seq or r_gid != self._gids[service]:
                raise Ros2RobotError(f"the ROS 2 robot's {name} answered another request (sequence number {r_seq}, "
                                     f"not {seq})")
            resp = deserialize(service, "Response", sample.payload.to_bytes())
            if resp.error:
                raise Ros2RobotError(f"the ROS 2 robot's {name} refused: {resp.error}")
            return result(service, resp)
        raise Ros2RobotError(
            f"no ROS 2 service {name} ({srv_type(service)}, {ifc.type_hash(srv_type(service))}) answered within "
            f"{self.timeout_s:g} s on domain {self.domain}: is the robot's node running, reachable from this "
            "session, and built with the same gazelab_msgs (docs/ros2.md)?")

    # the robot interface (robots/interface.py)
    @property
    def time(self) -> float:
        return self.t

    def configure(self, trial_id: str, config: dict) -> None:
        self.call("configure", trial_id, config)

    def start_action(self, arm, action, duration, target_xy, landmark):
        self.call("start_action", arm, action, duration, target_xy, landmark)

    def finish_action(self, arm):
        return self.call("finish_action", arm)

    def move_head(self, pan, tilt):
        self.call("move_head", pan, tilt)

    def frame(self):
        return self.call("get_frame", self.t)

    def advance(self, t_end):
        self.t, events = self.call("advance", t_end)
        return events

    # a simulator's (robots/interface.py, SimulatedRobot), if the robot serves them
    def spawn_object(self) -> str:
        return self.call("spawn_object", self.t)

    def landmarks(self):
        return self.call("get_landmarks", self.t)

    def true_xy(self, landmark_id: str):
        for lid, _, p in self.landmarks():
            if lid == landmark_id:
                return p[:2]
        raise Ros2RobotError(f"the ROS 2 robot's get_landmarks has no landmark {landmark_id!r} on the table")

    def close(self):
        for tok in self._tokens:
            tok.undeclare()
        self._tokens = []


# -- the robot's side: a node serving an object with the robot interface ------------------------
class RobotNode:
    """Serve `robot` (robots/interface.py's methods; a simulator's too, if it has them) as the ROS 2
    node `<namespace>` over rmw_zenoh. `make(trial_id, config)` is called by `configure` and returns
    the trial's robot. Calls are taken one at a time, in the thread that calls `serve`."""

    def __init__(self, session, make, domain: int = 0, namespace: str = NAMESPACE, simulator: bool = True):
        self.session, self.make, self.domain, self.namespace = session, make, int(domain), namespace
        ns, _, name = namespace.rpartition("/")
        self.node = Node(self.domain, _session_id(session), _node_id(namespace), ns or "/", name)
        self.robot = None
        self.calls = 0
        self.errors: list[str] = []
        self._queue: queue.Queue = queue.Queue()
        self._tokens = [session.liveliness().declare_token(self.node.token())]
        self._queryables = []
        served = SERVICES if simulator else ROBOT_SERVICES
        for i, service in enumerate(served, start=1):
            t = srv_type(service)
            self._tokens.append(session.liveliness().declare_token(
                self.node.entity_token(i, SERVICE, service_name(namespace, service), t, ifc.type_hash(t))))
            self._queryables.append(session.declare_queryable(
                service_key(self.domain, namespace, service), lambda q, s=service: self._queue.put((s, q)),
                complete=True))

    def _do(self, service: str, args: tuple):
        if service == "configure":
            self.robot = self.make(*args)
            return None
        if self.robot is None:
            raise RuntimeError("no trial is configured: call configure first")
        r = self.robot
        if service == "get_frame":
            return r.frame()
        if service == "advance":
            events = r.advance(*args)
            return r.time, events
        if service == "get_landmarks":
            return r.landmarks()
        if service == "spawn_object":
            return r.spawn_object()
        return getattr(r, service)(*args)

    def handle(self, service: str, query) -> None:
        req_att = bytes(query.attachment.to_bytes()) if query.attachment else b""
        try:
            seq, _, client_gid = parse_attachment(req_att)
        except ValueError as e:
            self.errors.append(f"{service}: {e}")
            query.reply_err(f"rmw_zenoh attachment expected: {e}")
            return
        try:
            req = deserialize(service, "Request", query.payload.to_bytes())
            resp = response(service, self._do(service, call_args(service, req)))
        except Exception as e:                          # the robot's own failure travels as the response's error
            self.errors.append(f"{service}: {e}")
            resp = response(service, None, error=f"{type(e).__name__}: {e}" or "failed")
        self.calls += 1
        query.reply(query.key_expr, serialize(service, "Response", resp),
                    attachment=attachment(seq, time.time_ns(), client_gid))

    def serve(self, stop=lambda: False, poll_s: float = 0.1) -> None:
        while not stop():
            try:
                service, query = self._queue.get(timeout=poll_s)
            except queue.Empty:
                continue
            try:
                self.handle(service, query)
            finally:
                query.drop()

    def close(self):
        for q in self._queryables:
            q.undeclare()
        for tok in self._tokens:
            tok.undeclare()
        self._queryables, self._tokens = [], []
