"""Fixtures for the ROS tests: a private roscore on a free loopback port, one in-process rospy node.

Tests that need ROS take the ``ros_node`` (or ``roscore``) fixture; it skips
with the install hint when ROS 1 is not importable, unless
``SCANNAV_REQUIRE_ROS=1`` (then it fails). ``make test`` runs
``scripts/install_ros.sh`` first, so there they run.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from scannav.ros import INSTALL_HINT, ros_available

REPO = Path(__file__).resolve().parents[2]


def pytest_configure(config):
    # Debian's rospy (1.15) still calls Condition.notifyAll(); nothing we can act on.
    config.addinivalue_line("filterwarnings", r"ignore:notifyAll\(\) is deprecated:DeprecationWarning")
    # The tests stop ROS processes with SIGINT, as Ctrl-C would. A shell that starts the suite in the
    # background (`cmd &` without job control) makes SIGINT ignored, children inherit that, and then
    # `rosbag record`'s wrapper never sees it (it exited 1 after its recorder child had closed the bag).
    # A handler, unlike "ignored", is reset to the default in every child we exec.
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)


def require_ros() -> None:
    """Skip (or fail under SCANNAV_REQUIRE_ROS=1) when ROS 1 is not importable or roscore is missing."""
    import shutil

    problem = None if ros_available() else INSTALL_HINT
    if problem is None and shutil.which("roscore") is None:
        problem = "roscore is not on PATH; run: bash scripts/install_ros.sh .venv"
    if problem:
        if os.environ.get("SCANNAV_REQUIRE_ROS") == "1":
            pytest.fail(problem)
        pytest.skip(problem)


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass(frozen=True)
class RosCore:
    """A running roscore: its URI and the environment child processes need to reach it."""

    uri: str
    env: dict


def stop_process(proc: subprocess.Popen, timeout_s: float = 10.0) -> int:
    """SIGINT the process group we started (clean ROS shutdown), then SIGKILL it if it lingers."""
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGINT)
        except ProcessLookupError:
            pass
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(5.0)
    return proc.returncode


@pytest.fixture(scope="session")
def roscore(tmp_path_factory) -> RosCore:
    """roscore on 127.0.0.1:<free port>, with ROS_HOME in a temp dir; killed at the end of the session."""
    require_ros()
    import rosgraph

    home = tmp_path_factory.mktemp("ros_home")
    port = _free_port()
    uri = f"http://127.0.0.1:{port}/"
    env = dict(os.environ, ROS_MASTER_URI=uri, ROS_IP="127.0.0.1", ROS_HOME=str(home),
               ROS_LOG_DIR=str(home / "log"), PYTHONUNBUFFERED="1", NUMBA_NUM_THREADS="1", OMP_NUM_THREADS="1")
    env.pop("ROS_HOSTNAME", None)
    log = open(home / "roscore.log", "wb")
    proc = subprocess.Popen(["roscore", "-p", str(port)], env=env, stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True)
    master = rosgraph.Master("/scannav_probe", master_uri=uri)
    deadline = time.monotonic() + 30.0
    while True:
        try:
            master.getPid()
            break
        except Exception:
            if proc.poll() is not None or time.monotonic() > deadline:
                stop_process(proc)
                pytest.fail(f"roscore did not come up on {uri}; log:\n{(home / 'roscore.log').read_text()[-2000:]}")
            time.sleep(0.1)
    for k in ("ROS_MASTER_URI", "ROS_IP", "ROS_HOME", "ROS_LOG_DIR"):
        os.environ[k] = env[k]
    os.environ.pop("ROS_HOSTNAME", None)
    yield RosCore(uri, env)
    stop_process(proc)
    log.close()


@pytest.fixture(scope="session")
def ros_node(roscore):
    """This test process as one rospy node (rospy allows one per process; nodes under test share it)."""
    import rospy

    # rospy.init_node would otherwise load /etc/ros/python_logging.conf with logging.config, which
    # closes every existing logging handler and re-levels the root logger of this shared pytest
    # process; with no config file rosgraph leaves logging alone (the child nodes still log).
    os.environ["ROS_PYTHON_LOG_CONFIG_FILE"] = os.devnull + ".scannav-no-ros-logging"
    rospy.init_node("scannav_pytest", anonymous=True, disable_signals=True)
    yield rospy
    rospy.signal_shutdown("tests finished")


class Recorder:
    """Subscribes to a topic and keeps (monotonic receive time, message) pairs."""

    def __init__(self, topic: str, msg_type):
        import rospy

        self.items: list[tuple[float, object]] = []
        self._lock = threading.Lock()
        self.sub = rospy.Subscriber(topic, msg_type, self._cb, queue_size=100)

    def _cb(self, msg) -> None:
        with self._lock:
            self.items.append((time.monotonic(), msg))

    def snapshot(self) -> list[tuple[float, object]]:
        with self._lock:
            return list(self.items)

    def clear(self) -> None:
        with self._lock:
            self.items.clear()

    def wait_for(self, pred, timeout_s: float):
        """First recorded (t, msg) satisfying ``pred(t, msg)``, waiting up to ``timeout_s``; None if none."""
        deadline = time.monotonic() + timeout_s
        seen = 0
        while True:
            items = self.snapshot()
            for t, m in items[seen:]:
                if pred(t, m):
                    return t, m
            seen = len(items)
            if time.monotonic() > deadline:
                return None
            time.sleep(0.005)

    def close(self) -> None:
        self.sub.unregister()


@pytest.fixture
def recorder(ros_node):
    """Factory for :class:`Recorder`s, unregistered after the test."""
    made: list[Recorder] = []

    def make(topic: str, msg_type) -> Recorder:
        r = Recorder(topic, msg_type)
        made.append(r)
        return r

    yield make
    for r in made:
        r.close()


def wait_connected(pub_or_sub, n: int = 1, timeout_s: float = 10.0) -> None:
    """Wait until a rospy publisher/subscriber has ``n`` connections (topic wiring is asynchronous)."""
    deadline = time.monotonic() + timeout_s
    while pub_or_sub.get_num_connections() < n:
        if time.monotonic() > deadline:
            raise AssertionError(f"{pub_or_sub.name}: no connection after {timeout_s} s")
        time.sleep(0.01)


def python_module_cmd(module: str, *args: str) -> list[str]:
    """Command line running ``python -m module args`` with this interpreter (the venv)."""
    return [sys.executable, "-m", module, *args]


def write_constant_onnx(path, action, hw=(64, 64)) -> None:
    """A depth-only ONNX graph whose ``action`` output is the constant ``action`` (depth is read, times 0,
    so the input is live): a foreign policy with the documented inputs, for the node's ONNX path."""
    import onnx
    from onnx import TensorProto, helper

    nodes = [helper.make_node("ReduceMean", ["depth"], ["m"], keepdims=0),
             helper.make_node("Mul", ["m", "zero"], ["z"]), helper.make_node("Add", ["z", "a"], ["action"])]
    graph = helper.make_graph(
        nodes, "constant", [helper.make_tensor_value_info("depth", TensorProto.FLOAT, [1, *hw, 1])],
        [helper.make_tensor_value_info("action", TensorProto.FLOAT, [1, 3])],
        initializer=[helper.make_tensor("zero", TensorProto.FLOAT, [], [0.0]),
                     helper.make_tensor("a", TensorProto.FLOAT, [1, 3], list(action))])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)])
    model.ir_version = 8
    onnx.save(model, str(path))


@contextlib.contextmanager
def sim_process(roscore, cmd: list[str], topics, log_path: Path, check_rc: bool = True):
    """Run a sim node command (``cmd``) against ``roscore`` until its first odometry on ``topics``; yields its
    log path, then stops it with SIGINT. ``check_rc``: a non-zero exit fails the test, with the log."""
    import rospy
    from nav_msgs.msg import Odometry

    log = open(log_path, "wb")
    proc = subprocess.Popen(cmd, env=roscore.env, cwd=REPO, stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True)
    try:
        try:
            rospy.wait_for_message(topics.resolve("odometry"), Odometry, timeout=120.0)
        except rospy.ROSException:
            stop_process(proc)
            pytest.fail(f"sim node published no odometry; log:\n{log_path.read_text()[-3000:]}")
        yield log_path
        rc = stop_process(proc)
    finally:
        if proc.poll() is None:
            stop_process(proc)
        log.close()
    if check_rc:
        assert rc == 0, f"sim node exited with {rc} on SIGINT; log:\n{log_path.read_text()[-3000:]}"


def reset_sim(topics, start_m, timeout_s: float = 5.0):
    """Publish the sim's reset and wait until odometry shows the drone at ``start_m`` (world frame, m);
    returns that position."""
    import numpy as np
    import rospy
    from nav_msgs.msg import Odometry
    from std_msgs.msg import Empty

    pub = rospy.Publisher(topics.resolve("reset"), Empty, queue_size=1)
    wait_connected(pub)
    pub.publish(Empty())
    deadline = time.monotonic() + timeout_s
    try:
        while time.monotonic() < deadline:
            p = rospy.wait_for_message(topics.resolve("odometry"), Odometry, timeout=2.0).pose.pose.position
            if np.allclose([p.x, p.y, p.z], start_m, atol=1e-6):
                return np.array([p.x, p.y, p.z])
    finally:
        pub.unregister()
    raise AssertionError("the sim did not reset")


@pytest.fixture(scope="session")
def ros_helpers():
    """The helpers above, for test modules (importing conftest by name is fragile across test trees)."""
    from types import SimpleNamespace

    return SimpleNamespace(Recorder=Recorder, wait_connected=wait_connected, stop_process=stop_process,
                           python_module_cmd=python_module_cmd, write_constant_onnx=write_constant_onnx,
                           sim_process=sim_process, reset_sim=reset_sim, repo=REPO)
