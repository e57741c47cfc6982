"""The simulated world: spawning, the magnet grasp's threshold, real contacts, placing, falling."""
import numpy as np
import pytest

from robots.description import load_robot
from robots.minjerk import MinJerkPath, min_jerk
from robots.sapien_sim.world import World

ROBOT = load_robot()
D = ROBOT.actions   # (mean, sd) per action


def arm_for(xy) -> str:
    return "left" if xy[1] >= 0 else "right"


def do(w: World, arm: str, action: str, target_xy=None, landmark=None, duration=None) -> dict:
    """Run one action to its end and return its result (world events go to w.events_seen)."""
    duration = D[action][0] if duration is None else duration
    w.start_action(arm, action, duration, target_xy, landmark)
    w.events_seen.extend(w.advance(w.time + duration))
    return w.finish_action(arm)


def make_world(threshold=0.01, seed=0, n=1) -> tuple[World, list[str]]:
    w = World(ROBOT, threshold, np.random.default_rng(seed))
    w.events_seen = []
    ids = [w.spawn_object() for _ in range(n)]
    w.events_seen.extend(w.advance(0.5))
    return w, ids


def pick(w: World, oid: str, offset=(0.0, 0.0)) -> tuple[str, dict, dict]:
    arm = arm_for(w.true_xy(oid))
    r1 = do(w, arm, "moveToObject", w.true_xy(oid) + np.asarray(offset), oid)
    r2 = do(w, arm, "graspObject", None, oid)
    return arm, r1, r2


def test_min_jerk_profile_starts_and_ends_at_rest_and_is_symmetric():
    tau = np.linspace(0, 1, 101)
    s = np.array([min_jerk(x) for x in tau])
    assert s[0] == 0 and s[-1] == 1 and abs(s[50] - 0.5) < 1e-12
    assert np.all(np.diff(s) >= 0)
    assert abs(s[1] - s[0]) < 1e-4 and abs(s[-1] - s[-2]) < 1e-4          # zero velocity at the ends
    p = MinJerkPath.through([(0, 0, 0), (1, 0, 0), (1, 2, 0)], [0, 1, 3])
    assert p.position(-1) == (0, 0, 0) and p.position(1) == (1, 0, 0) and p.position(9) == (1, 2, 0)
    assert p.position(2)[1] == pytest.approx(1.0)


def test_the_hand_travels_on_a_minimum_jerk_path_at_hover_height():
    w, (oid,) = make_world(seed=10)
    arm = arm_for(w.true_xy(oid))
    start = w.hand_position(arm)
    w.start_action(arm, "moveToObject", 2.0, w.true_xy(oid), oid)
    w.advance(w.time + 1.0)
    mid = w.hand_position(arm)
    w.advance(w.time + 1.0)
    end = w.hand_position(arm)
    assert np.allclose(mid, (start + end) / 2, atol=1e-9)                 # s(1/2) = 1/2
    assert end[2] == pytest.approx(ROBOT.hand.hover_height)
    assert np.linalg.norm(end[:2] - w.true_xy(oid)) < 5 * ROBOT.hand.controller_sd * np.sqrt(2)


def test_spawned_objects_stand_in_the_spawn_region_apart_from_every_landmark():
    w, ids = make_world(seed=3, n=8)
    o = ROBOT.objects
    assert ids == [f"obj-{i}" for i in range(1, 9)]
    lms = w.landmarks()
    assert [k for _, k, _ in lms].count("object") == 8 and [k for _, k, _ in lms].count("container") == 2
    for lid, kind, c in lms:
        if kind == "object":
            assert o.spawn_x[0] <= c[0] <= o.spawn_x[1]
            assert o.spawn_y[0] <= abs(c[1]) <= o.spawn_y[1]
            assert c[2] == pytest.approx(o.length / 2, abs=2e-3)               # standing on the table
    xy = np.array([c[:2] for _, _, c in lms])
    dist = np.linalg.norm(xy[:, None] - xy[None], axis=-1) + np.eye(len(xy))
    assert dist.min() >= o.min_separation - 1e-3
    assert len({np.sign(c[1]) for _, k, c in lms if k == "object"}) == 2       # both sides get objects


def test_perfect_pick_and_place_puts_the_object_in_the_container_and_removes_it():
    w, (oid,) = make_world(threshold=0.01, seed=1)
    arm, r1, r2 = pick(w, oid)
    assert (r1["outcome"], r1["arm_position"]) == ("success", "onObject")
    assert (r2["outcome"], r2["hand_status"], r2["arm_position"]) == ("success", "grasping", "onObject")
    assert w.held(arm) == oid and oid not in [lid for lid, _, _ in w.landmarks()]
    cid = ROBOT.arms[arm].container
    r3 = do(w, arm, "moveToContainer", w.true_xy(cid), cid)
    assert (r3["outcome"], r3["arm_position"], r3["hand_status"]) == ("success", "onContainer", "grasping")
    r4 = do(w, arm, "releaseObject")
    assert (r4["outcome"], r4["hand_status"]) == ("success", "empty") and w.held(arm) is None
    w.events_seen.extend(w.advance(w.time + 3.0))
    assert [(e["kind"], e["landmark"], e["container"]) for e in w.events_seen] == [("placed", oid, cid)]
    assert oid not in w.objects() and oid not in [lid for lid, _, _ in w.landmarks()]
    with pytest.raises(KeyError):
        w.true_xy(oid)


def test_grasp_fails_when_the_hand_is_off_by_more_than_the_threshold():
    w, (oid,) = make_world(threshold=0.01, seed=2)
    arm, r1, r2 = pick(w, oid, offset=(0.0, 0.014))
    assert r1["outcome"] == "failure" and r1["arm_position"] == "onTable"
    assert r2["outcome"] == "failure" and r2["hand_status"] == "empty" and r2["offset_m"] > 0.01
    assert w.held(arm) is None and oid in [lid for lid, _, _ in w.landmarks()]


def test_a_grasp_off_by_two_and_a_half_cm_pushes_the_object():
    w, (oid,) = make_world(threshold=0.01, seed=4)
    before = w.true_xy(oid)
    arm, _, r2 = pick(w, oid, offset=(0.025, 0.0))
    w.advance(w.time + 1.0)
    assert r2["outcome"] == "failure"
    moved = w.true_xy(oid) - before
    assert np.linalg.norm(moved) > 0.002
    assert moved[0] < 0          # pushed away from the hand, which came down on its +x side


def test_an_object_released_outside_the_table_falls_and_is_removed():
    w, (oid,) = make_world(threshold=0.01, seed=5)
    arm, _, r2 = pick(w, oid)
    assert r2["outcome"] == "success"
    home = np.array(ROBOT.arms[arm].home[:2])                # x < table.x[0]: off the table's near edge
    do(w, arm, "moveToObject", home, None)
    do(w, arm, "releaseObject")
    w.events_seen.extend(w.advance(w.time + 2.0))
    assert [(e["kind"], e["landmark"]) for e in w.events_seen] == [("fallen", oid)]
    assert oid not in w.objects()


def test_threshold_below_the_floor_is_raised_to_half_a_centimetre():
    w, (oid,) = make_world(threshold=0.001, seed=6)
    assert w.threshold == ROBOT.hand.threshold_floor == 0.005
    _, r1, r2 = pick(w, oid, offset=(0.003, 0.0))            # beyond 1 mm, within the 5 mm floor
    assert r1["outcome"] == "success" and r2["outcome"] == "success" and r2["offset_m"] > 0.001


def script(seed: int):
    w, ids = make_world(threshold=0.01, seed=seed, n=3)
    for oid in ids[:2]:
        arm, _, _ = pick(w, oid, offset=(0.006, -0.004))
        cid = ROBOT.arms[arm].container
        do(w, arm, "moveToContainer", w.true_xy(cid), cid)
        do(w, arm, "releaseObject")
    w.events_seen.extend(w.advance(w.time + 2.0))
    return w


def test_same_seed_and_calls_give_identical_worlds():
    a, b, c = script(7), script(7), script(8)
    assert a.events_seen == b.events_seen
    pa, pb = ([(lid, p.tolist()) for lid, _, p in w.landmarks()] for w in (a, b))
    assert pa == pb
    assert [h.tolist() for h in map(a.hand_position, ("left", "right"))] == \
           [h.tolist() for h in map(b.hand_position, ("left", "right"))]
    assert [(lid, p.tolist()) for lid, _, p in c.landmarks()] != pa


def test_quiet_stretches_are_skipped_not_simulated():
    w, _ = make_world(seed=9, n=5)
    sim = w.steps_simulated
    w.advance(w.time + 100.0)
    assert w.steps_simulated - sim < ROBOT.physics_rate_hz      # objects settle, then the clock just jumps
    assert w.steps_skipped > 90 * ROBOT.physics_rate_hz
    assert w.time == pytest.approx(100.5)


def test_a_settled_object_is_checked_again_once_it_wakes():
    """Sleeping objects are not re-checked every step (they cannot move); one that wakes is."""
    import sapien
    w, (oid,) = make_world()
    w.advance(w.time + 2.0)
    assert w._objects[oid].settled          # asleep on the table, found neither placed nor fallen
    cid, c = next(iter(w.containers.items()))
    o = w._objects[oid]
    o.entity.set_pose(sapien.Pose([c[0], c[1], ROBOT.containers.size[2] + 0.03]))
    o.body.wake_up()
    events = w.advance(w.time + 3.0)
    assert [(e["kind"], e["landmark"], e["container"]) for e in events] == [("placed", oid, cid)]


def test_settle_checks_wait_while_nothing_can_wake_and_resume_when_something_can():
    """Issue 21: with every free object asleep and the hands above the hover height, a step's settle
    check would find nothing, and is not made; a hand going low, a grasp or a release makes it again."""
    w, ids = make_world(seed=4, n=3)
    w.advance(w.time + 2.0)
    assert all(w._objects[i].settled for i in ids)
    checks = []
    check = w._check_objects
    w._check_objects = lambda t, ev, held: checks.append(t) or check(t, ev, held)
    step0 = w.steps_simulated
    arm, r1, r2 = pick(w, ids[0])
    assert r1["outcome"] and r2["outcome"]
    steps = w.steps_simulated - step0
    assert 0 < len(checks) < steps                       # some steps were checked, not all
    w._check_objects = check
    cid = w.robot.arms[arm].container                    # and the release is still seen to land
    do(w, arm, "moveToContainer", w.containers[cid][:2])
    do(w, arm, "releaseObject")
    w.advance(w.time + 3.0)
    assert ("placed", ids[0], cid) in [(e["kind"], e["landmark"], e["container"]) for e in w.events_seen]


@pytest.mark.parametrize("offset, reach, arrives, placed", [
    ((0.0, 0.049), "physics", True, False),    # over the container's wall: it arrives, the drop rests on the wall
    ((0.0, 0.03), "physics", True, True),      # inside the catch radius: physics drops it in
    ((0.0, 0.03), "threshold", False, None),   # the grasp threshold (1 cm) says it missed the container
])
def test_a_move_to_the_container_is_judged_by_where_the_hand_is_and_physics_decides_the_drop(offset, reach, arrives, placed):
    w = World(ROBOT, 0.01, np.random.default_rng(1), container_reach=reach)
    w.events_seen = []
    oid = w.spawn_object()
    w.events_seen.extend(w.advance(0.5))
    arm, _, r2 = pick(w, oid)
    assert r2["hand_status"] == "grasping"
    cid = ROBOT.arms[arm].container
    outward = np.asarray(offset) * (1 if arm == "left" else -1)
    r3 = do(w, arm, "moveToContainer", w.true_xy(cid) + outward, cid)
    assert (r3["outcome"] == "success") == arrives
    if placed is None:
        return
    do(w, arm, "releaseObject")
    w.events_seen.extend(w.advance(w.time + 3.0))
    assert any(e["kind"] == "placed" for e in w.events_seen) == placed


def test_a_paths_positions_at_many_times_equal_its_position_at_each_bit_for_bit():
    # the world plans a hand's positions for all the physics steps of an action at once
    # (World._plan); the event log stays the same only if every one is position()'s to the bit
    rng = np.random.default_rng(4)
    dt = 1 / load_robot().physics_rate_hz
    for _ in range(300):
        m = int(rng.integers(1, 4))
        times = np.sort(rng.uniform(0, 6, m))
        if m > 1 and rng.random() < 0.2:
            times[1] = times[0]                      # a segment of no length: at its end at once
        path = MinJerkPath.through(rng.normal(0, 0.3, (m, 3)), times)
        k = np.arange(int(rng.integers(0, 600)), int(rng.integers(600, 1500)))
        many = path.positions((k + 1) * dt)
        assert list(map(tuple, many.tolist())) == [path.position((int(i) + 1) * dt) for i in k]
