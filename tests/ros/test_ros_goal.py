"""Navigator goal and path topics end to end on a real roscore, with the sim node flying the ``corridor`` course.

The sim (a subprocess) runs with ``--publish-waypoints``. A scripted navigator
(depth + goal: turn toward the goal vector, full gas when facing it) is served
by :class:`PolicyNode` in this process:

1. on a private path topic: it holds with "no goal yet" and never flies; a goal
   in another frame is rejected (diagnostics count it) and it keeps holding; a
   ``PoseStamped`` goal makes it fly there, report "goal reached" and hold still;
   a ``Path`` replaces it, the waypoint index advances, the goal is reached
   again; an empty path clears it ("goal cleared");
2. on the default topics after a sim reset: it flies the course's own
   waypoints (latched by the sim) to the goal region without contact;
3. a goal-blind policy subscribes to neither topic and flies as before;
4. the real CLI with a hand-built ONNX graph that has a ``goal`` input (a
   foreign graph of the documented contract): it flies to a goal and reports
   "goal reached".
"""

from __future__ import annotations

import math
import os
import subprocess
import time

import numpy as np
import pytest

from scannav.ros import INSTALL_HINT, ros_available

if not ros_available():
    if os.environ.get("SCANNAV_REQUIRE_ROS") == "1":
        raise ImportError(INSTALL_HINT)
    pytest.skip(INSTALL_HINT, allow_module_level=True)

import rospy  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from nav_msgs.msg import Odometry, Path  # noqa: E402
from std_msgs.msg import Bool  # noqa: E402

from scannav.env.goal import route_waypoints  # noqa: E402
from scannav.ros import msgs  # noqa: E402
from scannav.ros.core import FLY, HOLD, CoreConfig  # noqa: E402
from scannav.ros.node import PolicyNode, PolicyNodeConfig  # noqa: E402
from scannav.ros.sim_world import TickedWorld  # noqa: E402
from scannav.ros.topics import Topics  # noqa: E402
from scannav.world.course_yaml import load_course  # noqa: E402

MAV = "goal_e2e"
TOPICS = Topics(mav=MAV)
PRIVATE = Topics(mav=MAV, path="/{mav}/test/path", goal="/{mav}/test/goal")  # stage 1: not the sim's path
RATE_HZ = 4.0
COURSE = "corridor"


class ScriptedNavigator:
    """Turn toward the goal vector; full gas when roughly facing it, none while turning; climb to its height."""

    obs_keys = ("depth", "goal")

    def act(self, obs):
        g = obs["goal"]
        assert g.shape == (4,) and g.dtype == np.float32 and obs["depth"].shape == (64, 64, 1)
        bearing = math.atan2(g[1], g[0])
        gas = 1.0 if abs(bearing) < 0.5 else -1.0
        return np.array([gas, np.clip(bearing / 0.5, -1, 1), np.clip(g[2] * g[3] / 0.3, -1, 1)])


class Forward:
    obs_keys = ("depth",)

    def act(self, obs):
        assert set(obs) == {"depth"}
        return np.array([-0.5, 0.0, 0.0])


def diag(msg) -> dict[str, str]:
    st = msg.status[0]
    return {"_message": st.message, "_level": st.level, **{kv.key: kv.value for kv in st.values}}


def xyz(p) -> np.ndarray:
    return np.array([p.x, p.y, p.z])


@pytest.fixture(scope="module")
def sim(roscore, ros_node, ros_helpers, tmp_path_factory):
    """``scannav ros sim --course corridor --publish-waypoints`` as a subprocess; yields its log path."""
    TickedWorld(load_course(COURSE)).render()  # compile / fill the numba cache here, not in the child
    cmd = ros_helpers.python_module_cmd("scannav", "ros", "sim", "--course", COURSE, "--mav", MAV,
                                        "--publish-waypoints")
    with ros_helpers.sim_process(roscore, cmd, TOPICS, tmp_path_factory.mktemp("sim") / "sim.log") as log_path:
        yield log_path


def reset_sim(ros_helpers) -> np.ndarray:
    return ros_helpers.reset_sim(TOPICS, load_course(COURSE).start.region.center_m)


def goal_msg(pos, frame="world") -> PoseStamped:
    return msgs.pose_stamped(pos, 0.0, rospy.Time.now(), frame)


def path_msg(points, frame="world") -> Path:
    stamp = rospy.Time.now()
    return Path(header=msgs.header(stamp, frame), poses=[msgs.pose_stamped(p, 0.0, stamp, "") for p in points])


def test_navigator_holds_flies_to_goal_and_path_and_reports_goal_reached(sim, recorder, ros_helpers):
    reset_sim(ros_helpers)
    odom = recorder(TOPICS.resolve("odometry"), Odometry)
    poses = recorder(TOPICS.resolve("command_pose"), PoseStamped)
    diags = recorder(TOPICS.resolve("diagnostics"), DiagnosticArray)
    gt = recorder(TOPICS.resolve("gt_collision"), Bool)
    pub_goal = rospy.Publisher(PRIVATE.resolve("goal"), PoseStamped, queue_size=10)
    pub_path = rospy.Publisher(PRIVATE.resolve("path"), Path, queue_size=10)
    node = PolicyNode(ScriptedNavigator(), PolicyNodeConfig(core=CoreConfig(rate_hz=RATE_HZ), topics=PRIVATE))
    sent = []
    node.command_listeners.append(lambda t, cmd: sent.append((t, cmd)))
    try:
        ros_helpers.wait_connected(pub_goal)
        ros_helpers.wait_connected(pub_path)
        ros_helpers.wait_connected(node.pub_diag)
        node.start()
        # 1. No target yet: holds at the start, and says why; the policy never runs.
        assert diags.wait_for(lambda t, m: diag(m)["_message"] == "no goal yet", 10.0), "no 'no goal yet' hold"
        time.sleep(1.0)
        d = diag(diags.snapshot()[-1][1])
        assert (d["mode"], d["goal/state"], d["goal/reached"], d["_level"]) == ("hold", "none", "False", 0)
        assert all(c.mode == HOLD for _, c in sent) and len(sent) >= 3
        # 2. A goal in another frame: rejected, counted, still holding.
        pub_goal.publish(goal_msg([3.5, 0.0, 1.5], frame="map"))
        got = diags.wait_for(lambda t, m: diag(m).get("rejected/goal") == "1", 5.0)
        assert got and diag(got[1])["mode"] == "hold" and diag(got[1])["_message"] == "no goal yet"
        # 3. A goal: flies (commands toward it), reaches it, holds there.
        t_goal = time.monotonic()
        pub_goal.publish(goal_msg([3.5, 0.0, 1.5]))
        got = diags.wait_for(lambda t, m: t > t_goal and diag(m)["mode"] == "fly", 5.0)
        assert got and diag(got[1])["goal/state"] == "active" and diag(got[1])["goal/source"] == "goal"
        got = diags.wait_for(lambda t, m: t > t_goal and diag(m)["_message"] == "goal reached", 20.0)
        assert got, f"goal not reached; last diagnostics {diag(diags.snapshot()[-1][1])}"
        d, t_reached = diag(got[1]), got[0]
        assert (d["mode"], d["goal/reached"], d["goal/waypoint_index"], d["goal/waypoints"]) == ("hold", "True", "0", "1")
        assert float(d["goal/distance_m"]) <= 1.0 and d["_level"] == 0
        flown = [c for t, c in sent if c.mode == FLY]
        assert len(flown) >= 4 and all(c.goal.source == "goal" for c in flown)
        time.sleep(1.0)
        holds = [m for t, m in poses.snapshot() if t > t_reached + 0.05]
        assert len(holds) >= 3 and all(np.array_equal(xyz(m.pose.position), xyz(holds[0].pose.position)) for m in holds)
        assert all(diag(m)["_message"] == "goal reached" for t, m in diags.snapshot() if t > t_reached)
        here = xyz(odom.snapshot()[-1][1].pose.pose.position)
        assert np.linalg.norm(here - [3.5, 0.0, 1.5]) < 1.3, here
        # 4. A path replaces it: the index advances to the second waypoint, then the goal is reached again.
        t_path = time.monotonic()
        pub_path.publish(path_msg([[5.5, 0.5, 1.5], [7.5, -0.5, 1.8]]))
        got = diags.wait_for(lambda t, m: t > t_path and diag(m)["mode"] == "fly"
                             and diag(m)["goal/waypoint_index"] == "1", 20.0)
        assert got and diag(got[1])["goal/source"] == "path" and diag(got[1])["goal/waypoints"] == "2"
        # After the first diagnostics that fly the path: one already in flight when the path was sent
        # can still say "goal reached" for the old goal (seen in CI), and diagnostics arrive in order.
        t_flying = got[0]
        got = diags.wait_for(lambda t, m: t > t_flying and diag(m)["_message"] == "goal reached", 20.0)
        assert got and diag(got[1])["goal/waypoint_index"] == "1"
        # 5. An empty path clears the target: "goal cleared", holding.
        t_clear = time.monotonic()
        pub_path.publish(path_msg([]))
        got = diags.wait_for(lambda t, m: t > t_clear and diag(m)["_message"] == "goal cleared", 5.0)
        assert got and diag(got[1])["mode"] == "hold"
    finally:
        node.shutdown()
        pub_goal.unregister()
        pub_path.unregister()
    assert not gt.snapshot(), "ground-truth contact"


def test_navigator_flies_the_course_waypoints_the_sim_publishes(sim, recorder, ros_helpers):
    course = load_course(COURSE)
    want = route_waypoints(course.route_m, 5.0, course.goal.region.center_m)[0]
    reset_sim(ros_helpers)  # the sim publishes its waypoints again (latched)
    latched = rospy.wait_for_message(TOPICS.resolve("path"), Path, timeout=5.0)
    assert latched.header.frame_id == "world"
    np.testing.assert_allclose([xyz(p.pose.position) for p in latched.poses], want, atol=1e-9)
    odom = recorder(TOPICS.resolve("odometry"), Odometry)
    diags = recorder(TOPICS.resolve("diagnostics"), DiagnosticArray)
    gt = recorder(TOPICS.resolve("gt_collision"), Bool)
    node = PolicyNode(ScriptedNavigator(), PolicyNodeConfig(core=CoreConfig(rate_hz=RATE_HZ), topics=TOPICS))
    try:
        node.start()
        got = diags.wait_for(lambda t, m: diag(m)["_message"] == "goal reached", 40.0)
        assert got, f"course goal not reached; last diagnostics {diag(diags.snapshot()[-1][1])}"
        seen = [diag(m) for _, m in diags.snapshot()]
        flying = [d for d in seen if d["mode"] == "fly"]
        assert {d["goal/waypoint_index"] for d in flying} == {"0", "1"}  # both waypoints flown to, in order
        assert [d["goal/waypoint_index"] for d in flying] == sorted(d["goal/waypoint_index"] for d in flying)
        assert all(d["goal/source"] == "path" and d["goal/waypoints"] == str(len(want)) for d in flying)
        # The pose 0.5 s of sim time after "goal reached" (holding), by the messages' own stamps: under CPU load
        # the recorder's callbacks can lag the node's, so its last message may predate the diagnostics (seen once
        # with other jobs on both cores).
        after = got[1].header.stamp.to_sec() + 0.5
        held = odom.wait_for(lambda t, m: m.header.stamp.to_sec() >= after, 10.0)
        assert held, "no odometry after the goal was reached"
    finally:
        node.shutdown()
    end = xyz(held[1].pose.pose.position)
    lo, hi = np.array(course.goal.region.lo_m), np.array(course.goal.region.hi_m)
    assert np.all(end >= lo - 0.5) and np.all(end <= hi + 0.5), end  # reached = within 1 m of the centre
    assert np.linalg.norm(end - want[-1]) < 1.3, end
    assert not gt.snapshot(), "ground-truth contact"


def test_goal_blind_policy_has_no_goal_topics_and_flies_as_before(sim, recorder, ros_helpers):
    reset_sim(ros_helpers)
    poses = recorder(TOPICS.resolve("command_pose"), PoseStamped)
    diags = recorder(TOPICS.resolve("diagnostics"), DiagnosticArray)
    node = PolicyNode(Forward(), PolicyNodeConfig(core=CoreConfig(rate_hz=RATE_HZ), topics=TOPICS))
    try:
        names = {s.resolved_name for s in node._subs}
        assert TOPICS.resolve("goal") not in names and TOPICS.resolve("path") not in names
        assert node.core.goal is None and set(node.n_rejected) == {"rgb", "depth", "camera_info", "odom"}
        node.start()
        got = poses.wait_for(lambda t, m: True, 10.0)
        assert got
        got = diags.wait_for(lambda t, m: diag(m)["mode"] == "fly", 5.0)
        assert got and not any(k.startswith("goal/") for k in diag(got[1]))
    finally:
        node.shutdown()


def write_goal_seeking_onnx(path, hw=(64, 64)) -> None:
    """A foreign navigator graph: inputs depth (1, H, W, 1) and goal (1, 4); action = (1, clip(2 * goal_y), 0).

    Depth is read (times 0) so the input is live. Full gas and a turn toward the
    target: enough to reach a goal ahead in the empty corridor.
    """
    import onnx
    from onnx import TensorProto, helper

    nodes = [helper.make_node("ReduceMean", ["depth"], ["m"], keepdims=0),  # (1,)
             helper.make_node("Mul", ["m", "zero"], ["z"]),
             helper.make_node("MatMul", ["goal", "sel"], ["lin"]),  # (1, 3) = (0, 2 * goal_y, 0)
             helper.make_node("Add", ["lin", "bias"], ["pre"]),
             helper.make_node("Clip", ["pre", "lo", "hi"], ["clipped"]),
             helper.make_node("Add", ["clipped", "z"], ["action"])]
    sel = np.zeros((4, 3), np.float32)
    sel[1, 1] = 2.0
    graph = helper.make_graph(
        nodes, "goal_seeking",
        [helper.make_tensor_value_info("depth", TensorProto.FLOAT, [1, *hw, 1]),
         helper.make_tensor_value_info("goal", TensorProto.FLOAT, [1, 4])],
        [helper.make_tensor_value_info("action", TensorProto.FLOAT, [1, 3])],
        initializer=[helper.make_tensor("zero", TensorProto.FLOAT, [], [0.0]),
                     helper.make_tensor("sel", TensorProto.FLOAT, [4, 3], sel.ravel().tolist()),
                     helper.make_tensor("bias", TensorProto.FLOAT, [1, 3], [1.0, 0.0, 0.0]),
                     helper.make_tensor("lo", TensorProto.FLOAT, [], [-1.0]),
                     helper.make_tensor("hi", TensorProto.FLOAT, [], [1.0])])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    onnx.save(model, str(path))


def test_cli_node_serves_an_onnx_navigator(sim, roscore, recorder, ros_helpers, tmp_path):
    from scannav.agent.onnx_policy import load_onnx_policy

    write_goal_seeking_onnx(tmp_path / "nav.onnx")
    try:
        load_onnx_policy(tmp_path / "nav.onnx")
    except ValueError as e:
        if "inputs must be named" in str(e):
            pytest.skip(f"the ONNX loader does not take a 'goal' input yet (agent side of issue 17): {e}")
        raise
    start = reset_sim(ros_helpers)
    diags = recorder(TOPICS.resolve("diagnostics"), DiagnosticArray)
    odom = recorder(TOPICS.resolve("odometry"), Odometry)
    pub_goal = rospy.Publisher(TOPICS.resolve("goal"), PoseStamped, queue_size=1, latch=True)
    target = start + [3.0, 0.0, 0.0]
    pub_goal.publish(goal_msg(target))  # latched: the node gets it when it subscribes
    log_path = tmp_path / "node.log"
    cmd = ros_helpers.python_module_cmd("scannav", "ros", "node", "--policy", str(tmp_path / "nav.onnx"),
                                        "--mav", MAV, "--rate", str(RATE_HZ), "--course", COURSE,
                                        "--path-topic", "/{mav}/test/cli_path")  # not the sim's course path
    with open(log_path, "wb") as log:
        proc = subprocess.Popen(cmd, env=roscore.env, cwd=ros_helpers.repo, stdout=log,
                                stderr=subprocess.STDOUT, start_new_session=True)
        try:
            got = diags.wait_for(lambda t, m: diag(m)["_message"] == "goal reached", 60.0)
            assert got, f"no 'goal reached' from the CLI node; log:\n{log_path.read_text()[-3000:]}"
            assert any(diag(m)["mode"] == "fly" for _, m in diags.snapshot())
        finally:
            rc = ros_helpers.stop_process(proc)
            pub_goal.unregister()
    assert rc == 0, f"node exited with {rc}; log:\n{log_path.read_text()[-3000:]}"
    assert np.linalg.norm(xyz(odom.snapshot()[-1][1].pose.pose.position) - target) < 1.3
    text = log_path.read_text()
    assert "navigator: goals on /goal_e2e/scan/goal" in text and "goal reached" in text
