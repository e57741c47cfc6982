"""The checks of the conformance suite: pure functions of a recording (the `Player` of
orchestrator/conformance/player.py, after its trial) to `Check`s. `judge` checks seq order, the
time rules (sim time monotonic, each fixation costs decision + saccade, action durations from the
description's Gaussians, results at the right time), the frames (one per fixation, aimed where
commanded, containers where the camera model puts them), the world events, the summary and the
log; `timeout_checks`, that a driver whose answers stop fails the trial in time.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from orchestrator.conformance.player import DECOY
from protocol import keys
from protocol.messages import ARMS
from robots.camera import look_at, project

EPS = 1e-6              # s: sim-time equalities
ANGLE_TOL = 0.5         # degrees: the head's odometry vs. the commanded fixation
PIXEL_TOL = 2.0         # px: a container's detection vs. the camera model
SD_LIMIT = 6.0          # an action duration more than this many sd from its mean is not from its Gaussian
TIMEOUT_SLACK_S = 5.0   # wall seconds past response_timeout_s a driver may take to notice


@dataclass
class Check:
    name: str
    ok: bool
    reason: str = ""


def judge(rec, clock: str = "sim") -> list[Check]:
    out: list[Check] = []

    def check(name, bad: list[str], none_ok: str = ""):
        out.append(Check(name, not bad, "; ".join(bad[:3]) + (f" (and {len(bad) - 3} more)" if len(bad) > 3 else "")
                         or none_ok))

    evs = [e for _, e in rec.events]
    r, cost = rec.robot, rec.robot.fixation_cost
    check("every event and message matches its schema", rec.invalid)
    if not evs:
        out.append(Check("the driver publishes events", False, "no event came after the start command"))
        return out
    first = evs[0]
    check("the first event starts the trial", [] if (first["seq"], first["kind"], first["frame"], sorted(first["acting"]),
                                                      first["t"]) == (0, "start", True, list(ARMS), 0.0)
          else [f"event 0 must be kind start, frame, acting both arms, t 0; got seq {first['seq']} kind "
                f"{first['kind']} frame {first['frame']} acting {first['acting']} t {first['t']}"])
    check("events come once each, in seq order",
          [f"event {i} came as seq {e['seq']}" for i, e in enumerate(evs) if e["seq"] != i][:1])
    check("sim time never goes back, and stays within the trial's duration",
          [f"event {b['seq']} at t {b['t']} after event {a['seq']} at t {a['t']}" for a, b in zip(evs, evs[1:])
           if b["t"] < a["t"] - EPS] + [f"event {e['seq']} at t {e['t']} > duration {rec.config.duration_s}"
                                         for e in evs if e["t"] > rec.config.duration_s + EPS])
    tags = []
    for key, e in rec.events:
        want = keys.sim_event(rec.trial, keys.event_tag(e["frame"], e["acting"]))
        if key != want:
            tags.append(f"event {e['seq']} on {key}, its content says {want}")
        kind = "start" if e["seq"] == 0 else ("frame" if e["frame"] else "arm")
        if e["kind"] != kind:
            tags.append(f"event {e['seq']} is kind {e['kind']}, expected {kind}")
        if (e["camera"] is not None) != e["frame"]:
            tags.append(f"event {e['seq']}: frame is {e['frame']} but camera is {'present' if e['camera'] else 'absent'}")
        if e.get("truth") is not None and rec.config.strategy != "oracle":
            tags.append(f"event {e['seq']} carries truth outside an oracle trial")
    check("each event's key tag, kind and camera agree with its content", tags)
    out += _frame_checks(rec, evs, clock)
    out += _arm_checks(rec, evs, clock)
    out += _bad_checks(rec, evs)
    out += _world_checks(rec, evs)
    out += _end_checks(rec, evs, clock)
    return out

def _frame_checks(rec, evs, clock) -> list[Check]:
    r, cost, out = rec.robot, rec.robot.fixation_cost, []
    frames = [e for e in evs if e["frame"]]
    bad_t = []
    # Sec. 5.3: on the sim clock a fixation costs decision + saccade exactly; on the wall clock
    # the decision takes what the gaze really takes, and the saccade at least its time
    least = cost if clock == "sim" else r.saccade
    for a, b in zip(frames, frames[1:]):
        dt = b["t"] - a["t"]
        if dt < least - EPS or (clock == "sim" and dt > cost + EPS):
            bad_t.append(f"frames {a['seq']} and {b['seq']} are {dt:.6f} s apart")
    name = (f"a fixation costs decision + saccade ({r.decision:g} + {r.saccade:g} s)" if clock == "sim" else
            f"a fixation takes the gaze's decision and at least the saccade ({r.saccade:g} s)")
    out.append(Check(name, not bad_t, "; ".join(bad_t[:3])))
    aim, head, cam = [], np.asarray(r.head.position, float), r.camera
    for (seq, target), e in zip(rec.gaze_sent, frames):
        c = e["camera"]
        if c is None:
            continue
        if not np.allclose(c["fixation"], target, atol=1e-9):
            aim.append(f"frame {e['seq']} says fixation {c['fixation']}, the command (seq {seq}) said {target}")
        pan, tilt = look_at(head, np.asarray(target))
        pan, tilt = float(np.clip(pan, *r.head.pan_limits)), float(np.clip(tilt, *r.head.tilt_limits))
        if abs(c["pan"] - pan) > ANGLE_TOL or abs(c["tilt"] - tilt) > ANGLE_TOL:
            aim.append(f"frame {e['seq']}: head at pan {c['pan']:.2f} tilt {c['tilt']:.2f}, the target asks "
                       f"{pan:.2f} {tilt:.2f} (tolerance {ANGLE_TOL} degrees)")
        if list(c["fov"]) != list(rec.config.fov):
            aim.append(f"frame {e['seq']}: fov {c['fov']}, the trial's is {list(rec.config.fov)}")
    out.append(Check("every fixation ends with a frame, aimed where the gaze commanded",
                     not aim and len(frames) >= min(2, len(rec.gaze_sent)), "; ".join(aim[:3])))
    dets, gone = [], set()
    for e in evs:
        c = e["camera"]
        if c is None:
            gone |= {w["landmark"] for w in e["world"]}
            continue
        ids = [d["landmark"] for d in c["detections"]]
        if len(set(ids)) != len(ids):
            dets.append(f"frame {e['seq']} detects a landmark twice")
        for d in c["detections"]:
            if not (0 <= d["u"] < cam.width and 0 <= d["v"] < cam.height):
                dets.append(f"frame {e['seq']}: {d['landmark']} at ({d['u']:.1f}, {d['v']:.1f}) is outside the image")
            if d["landmark"] in gone:
                dets.append(f"frame {e['seq']} detects {d['landmark']}, placed or fallen before")
        by_id = {d["landmark"]: d for d in c["detections"]}
        for arm in ARMS:
            cid = r.arms[arm].container
            p = np.array([[*getattr(r.containers, arm), r.landmark_height("container")]])
            uv, vis = project(head, c["pan"], c["tilt"], p, cam.width, cam.height, tuple(c["fov"]))
            u, v = uv[0]
            inside = vis[0] and PIXEL_TOL <= u < cam.width - PIXEL_TOL and PIXEL_TOL <= v < cam.height - PIXEL_TOL
            if inside and cid not in by_id:
                dets.append(f"frame {e['seq']}: {cid} is in view at ({u:.0f}, {v:.0f}) but not detected")
            if cid in by_id and vis[0] and math.hypot(by_id[cid]["u"] - u, by_id[cid]["v"] - v) > PIXEL_TOL:
                dets.append(f"frame {e['seq']}: {cid} detected at ({by_id[cid]['u']:.1f}, {by_id[cid]['v']:.1f}), "
                            f"the camera model puts it at ({u:.1f}, {v:.1f})")
        gone |= {w["landmark"] for w in e["world"]}
    out.append(Check(f"detections are in the image, once each, containers within {PIXEL_TOL:g} px of the camera model",
                     not dets, "; ".join(dets[:3])))
    return out

def _arm_checks(rec, evs, clock) -> list[Check]:
    r, out = rec.robot, []
    acting, busy = [], {a: None for a in ARMS}
    for e in evs:
        ended = {x["arm"] for x in e["arm_results"]}
        for arm in ARMS:
            if busy[arm] is not None and arm not in ended and arm in e["acting"]:
                acting.append(f"event {e['seq']} names {arm} in acting while its action of seq {busy[arm]} is under way")
            if arm in ended and arm not in e["acting"]:
                acting.append(f"event {e['seq']} carries {arm}'s result but does not name it in acting")
            if arm in ended and busy[arm] is None:
                acting.append(f"event {e['seq']} carries a result for {arm}, which had no action under way")
            if arm in ended:
                busy[arm] = None
        for arm in e["acting"]:
            sent = next((c for c in rec.arm_sent[arm] if c["seq"] == e["seq"]), None)
            busy[arm] = None if sent is None or sent["action"] == "noAction" else e["seq"]
        if e["frame"]:
            for arm in ARMS:
                if busy[arm] is None and arm not in e["acting"]:
                    acting.append(f"frame {e['seq']} leaves the idle {arm} arm out of acting")
    out.append(Check("acting names exactly the arms whose action ended, and idle arms at each frame",
                     not acting, "; ".join(acting[:3])))
    cmds = []
    last = {a: -1 for a in ARMS}
    for e in evs:
        if e["commands"] != last:
            cmds.append(f"event {e['seq']} says commands {e['commands']}, the last answered were {last}")
        for arm in e["acting"]:
            last = {**last, arm: e["seq"]}
    out.append(Check("event.commands names the last command applied for each arm", not cmds, "; ".join(cmds[:3])))
    # durations: the driver's log says what it drew; the events must agree
    logged = {a: [rec["data"] for rec in records(rec) if rec["kind"] == "action" and rec["source"] == a] for a in ARMS}
    dur, timing = [], []
    for arm in ARMS:
        started = [c for c in rec.arm_sent[arm] if c["action"] != "noAction" and c["seq"] in
                   {e["seq"] for e in evs}]
        started = started[:len(logged[arm])] if rec.summary is None else started
        if len(started) != len(logged[arm]):
            dur.append(f"{arm}: {len(started)} actions commanded, {len(logged[arm])} logged")
            continue
        t_of = {e["seq"]: e["t"] for e in evs}
        by_seq = {c["seq"]: (res, t) for a, c, res, t in rec.results if a == arm and c is not None}
        for c, d in zip(started, logged[arm]):
            if (d.get("action"), d.get("landmark")) != (c["action"], c["landmark"]):
                dur.append(f"{arm} seq {c['seq']}: logged {d.get('action')} {d.get('landmark')}, commanded "
                           f"{c['action']} {c['landmark']}")
                continue
            k, (mean, sd) = float(d.get("duration", -1)), r.actions[c["action"]]
            if k < r.min_duration - EPS or (k > r.min_duration + EPS and abs(k - mean) > SD_LIMIT * sd + EPS):
                dur.append(f"{arm} {c['action']} lasted {k:.3f} s, not from N({mean}, {sd}^2) clipped at {r.min_duration}")
            end, t0 = by_seq.get(c["seq"]), t_of[c["seq"]]
            late = r.fixation_cost if rec.config.arm_decisions == "after_fixation" else 0.0
            if end is None:
                # it must have ended too late for an event of the trial to carry its result
                if clock == "sim" and rec.summary is not None and t0 + k + late < evs[-1]["t"] - EPS:
                    timing.append(f"{arm} {c['action']} of seq {c['seq']} ended at {t0 + k:.3f} s "
                                  f"but no event carried its result")
                continue
            res, t_end = end
            if clock == "wall":
                late = math.inf
            if res["action"] != c["action"] or res.get("landmark") != c["landmark"]:
                timing.append(f"{arm}: the result of seq {c['seq']} is for {res['action']} {res.get('landmark')}")
            if not (t0 + k - EPS <= t_end <= t0 + k + late + EPS):
                timing.append(f"{arm} {c['action']} started at {t0:.3f} s for {k:.3f} s, its result came at {t_end:.3f} s")
    out.append(Check("action durations are drawn from the description's Gaussians (Sec. 3.1)", not dur, "; ".join(dur[:3])))
    when = ("at its end" if rec.config.arm_decisions == "on_action_end"
            else "with the first frame after its end")
    out.append(Check(f"each action's result comes once, {when}", not timing, "; ".join(timing[:3])))
    return out

def _bad_checks(rec, evs) -> list[Check]:
    if rec.bad_at is None:
        return [Check("bad commands are rejected, counted and reported, and the trial goes on", False,
                      "no event with an acting arm came after seq 3 to send them with")]
    sim_errors = [e for e in rec.errors if e["service"] == "sim"]
    bad = []
    count = max((e["count"] for e in sim_errors), default=0)
    n_bad = len(rec.bad_sent)
    if count != n_bad:
        bad.append(f"the driver counted {count} rejected messages, {n_bad} were bad ({', '.join(rec.bad_sent)})")
    if len([e for e in sim_errors if not e["fatal"]]) != n_bad:
        bad.append(f"{len([e for e in sim_errors if not e['fatal']])} non-fatal error reports, expected one per bad command")
    if any(e["fatal"] for e in sim_errors):
        bad.append("a bad command failed the trial: " + next(e["error"] for e in sim_errors if e["fatal"]))
    acted = [r for r in records(rec) if r["kind"] == "action" and r["data"].get("landmark") == DECOY]
    if acted:
        bad.append(f"the driver acted on a bad command: it started {acted[0]['data'].get('action')} for "
                   f"{acted[0]['source']} at t {acted[0]['t']}")
    nxt = next((e for e in evs if e["seq"] == rec.bad_at + 1), None)
    if nxt is None:
        ended = rec.summary is not None and rec.summary.get("status") == "completed"
        bad.append(f"no event came after seq {rec.bad_at}, where the bad commands were sent"
                   + (" (the trial ended there: give it a longer --duration)" if ended else ""))
    else:
        arm = evs[rec.bad_at]["acting"][0]
        if nxt["commands"][arm] != rec.bad_at:
            bad.append(f"after the bad commands the driver applied {arm}'s command of seq {nxt['commands'][arm]}, "
                       f"not the good one of seq {rec.bad_at}")
    return [Check("bad commands are rejected, counted and reported, and the trial goes on", not bad, "; ".join(bad))]

def _world_checks(rec, evs) -> list[Check]:
    bad, seen = [], set()
    for a, b in zip(evs, evs[1:]):
        for w in b["world"]:
            if not a["t"] - EPS <= w["t"] <= b["t"] + EPS:
                bad.append(f"event {b['seq']} (t {b['t']}) reports {w['kind']} {w['landmark']} at t {w['t']}, "
                           f"not since event {a['seq']} (t {a['t']})")
            if w["landmark"] in seen:
                bad.append(f"{w['landmark']} reported {w['kind']} twice")
            seen.add(w["landmark"])
            if w["kind"] == "placed" and w.get("container") not in {x.container for x in rec.robot.arms.values()}:
                bad.append(f"{w['landmark']} placed in {w.get('container')!r}, not a container")
    out = [Check("world events are reported once, with the first event after they happen", not bad, "; ".join(bad[:3]))]
    placed = sum(w["kind"] == "placed" for e in evs for w in e["world"])
    out.append(Check("a scripted pick & place places an object in a container", placed > 0,
                     f"{placed} placed" if placed else f"nothing was placed in the trial's {evs[-1]['t']:.0f} s "
                     "(one pick & place takes about 10 to 20 s)"))
    return out

def records(rec) -> list[dict]:
    return [rec for batch in rec.log_batches for rec in batch]

def _end_checks(rec, evs, clock) -> list[Check]:
    out, s = [], rec.summary
    if s is None:
        fatal = [e for e in rec.errors if e["fatal"]]
        why = f"a fatal error: {fatal[0]['service']}: {fatal[0]['error']}" if fatal else \
            f"no summary; the last event was seq {evs[-1]['seq']}"
        return [Check("the trial ends with a summary", False, why)]
    bad = []
    if s.get("status") != "completed":
        bad.append(f"status {s.get('status')}: {s.get('error')}")
    want = {"events": len(evs), "fixations": sum(e["frame"] for e in evs),
            "actions": {a: sum(c["action"] != "noAction" for c in rec.arm_sent[a]) for a in ARMS},
            }
    for k, v in want.items():
        if k in s and s[k] != v:
            bad.append(f"summary {k} {s[k]}, the events say {v}")
    # an object may come to rest after the last event: the log has every placement
    told_placed = sum(w["kind"] == "placed" for e in evs for w in e["world"])
    logged_placed = sum(r["kind"] == "placed" for r in records(rec))
    if "objects_placed" in s and not told_placed <= s["objects_placed"] == logged_placed:
        bad.append(f"summary objects_placed {s.get('objects_placed')}, the events carried {told_placed}, "
                   f"the log has {logged_placed}")
    told = {a: sum(res["outcome"] == "failure" for x, _, res, _ in rec.results if x == a) for a in ARMS}
    for a in ARMS:      # an action may fail after the last event that could carry its result
        if isinstance(s.get("failures"), dict) and not told[a] <= s["failures"].get(a, -1) <= want["actions"][a]:
            bad.append(f"summary failures {s['failures']}, the events carried {told}")
    t = s.get("sim_time_s")
    if clock == "sim" and (t is None or abs(t - rec.config.duration_s) > EPS):
        bad.append(f"sim_time_s {t}, the trial's duration is {rec.config.duration_s}")
    out.append(Check("the trial ends with a summary that agrees with its events", not bad, "; ".join(bad[:3])))
    recs, bad = records(rec), []
    if [r["seq"] for r in recs] != list(range(len(recs))):
        bad.append("log record numbers are not 0, 1, 2, ... in order")
    if rec.summary_after_logs != len(rec.log_batches):
        bad.append(f"{len(rec.log_batches) - rec.summary_after_logs} log batch(es) came after the summary")
    if not recs or (recs[-1]["source"], recs[-1]["kind"]) != ("trial", "end"):
        bad.append("the log does not end with the trial's end record")
    fix = [r["data"] for r in recs if r["kind"] == "fixation"]
    if len(fix) != want["fixations"]:
        bad.append(f"{len(fix)} fixation records for {want['fixations']} frames")
    elif any(not np.allclose(f.get("target"), tgt) for f, (_, tgt) in zip(fix, rec.gaze_sent)):
        bad.append("the logged fixation targets are not the commanded ones")
    out.append(Check("the log: every record once, in order, fixations as commanded, all before the summary",
                     not bad, "; ".join(bad[:3])))
    return out

def timeout_checks(rec) -> list[Check]:
    """The timeout phase: the player stopped answering at event `mute_from`."""
    limit = rec.config.response_timeout_s
    name = f"a driver that gets no answer fails the trial after response_timeout_s ({limit:g} s)"
    if rec.muted_at is None:
        return [Check(name, False, f"the trial never reached event {rec.mute_from}")]
    fatal = [e for e in rec.errors if e["fatal"]]
    if rec.summary is None and not fatal:
        return [Check(name, False, f"no summary and no fatal error within {limit + TIMEOUT_SLACK_S:g} s of event "
                                   f"{rec.mute_from}, the first left unanswered")]
    if rec.summary is not None and rec.summary.get("status") != "failed":
        return [Check(name, False, f"the trial ended with status {rec.summary.get('status')!r}, not failed")]
    waited = (rec.summary_at or time.monotonic()) - rec.muted_at
    if waited < limit - 0.05:
        return [Check(name, False, f"it failed the trial after {waited:.2f} s, before the {limit:g} s allowed")]
    why = rec.summary["error"] if rec.summary is not None else fatal[0]["error"]
    return [Check(name, True, f"after {waited:.1f} s: {why}")]
