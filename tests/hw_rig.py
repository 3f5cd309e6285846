"""The emulated rig for bridge tests: two GRBL emulators on real ptys, the bridge node over DDS."""

from __future__ import annotations

import contextlib
import re
import threading
import time

import numpy as np
import pytest

from ctr_description.constraints import is_feasible
from ctr_description.loader import load_robot
from ctr_hw_bridge.grbl_emulator import GrblEmulator, PtyEmulator
from ctr_hw_bridge.grbl_protocol import RigMapping

ROBOT = load_robot("rig_3tube")
MAPPING = RigMapping(ROBOT)
NAMES = ROBOT.joint_names
STEPS = np.array(MAPPING.steps())


def make_emulator(board: str, link: str, **options) -> PtyEmulator:
    """An emulated board as ``ctr-grbl settings`` configures it, 3 mm (or 3 deg) below its switches."""
    settings = MAPPING.expected_settings(board)
    settings[24] = 600.0  # fast homing locate phase (not part of what the description implies)
    settings[26] = 10  # 10 ms switch debounce instead of 250 ms: shorter homing cycles
    settings.update(options.pop("settings", {}))
    options.setdefault("switch_distance", (3.0, 3.0, 3.0))
    return PtyEmulator(GrblEmulator(settings, rotary=board == "rotation", **options), link=link)


def physical_q(emulators: dict) -> np.ndarray:
    """The carriages' physical joint positions (switch = machine 0 = the homed origin), SI."""
    q = np.zeros(len(NAMES))
    for b, pe in emulators.items():
        phys = pe.emulator.physical_position()
        for j in MAPPING.board_joints(b):
            q[j.index] = j.to_joint(phys["XYZ".index(j.axis)])
    return q


class PhysicalSampler:
    """Samples the physical translations every 2 ms; records any pose outside the constraints."""

    def __init__(self, emulators: dict, tol: float = 5e-6) -> None:
        self.emulators = emulators
        self.tol = tol  # a switch trips within a step or two of machine 0
        self.samples = 0
        self.violations: list[tuple[float, list[float]]] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            q = physical_q(self.emulators)
            q[ROBOT.n_tubes:] = 0.0  # the rig's rotations are unbounded
            self.samples += 1
            if not is_feasible(ROBOT, q, tol=self.tol):
                ell = (ROBOT.lengths + q[:ROBOT.n_tubes]) * 1e3
                self.violations.append((time.monotonic(), [round(v, 3) for v in ell]))
            time.sleep(0.002)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join()


class Rig:
    """Two emulators, the bridge node and a client node with service clients and recorders."""

    def __init__(self, ros, tmp_path, watchdog: float = 0.5, emulator_options: dict | None = None,
                 **overrides) -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.parameter import Parameter
        from sensor_msgs.msg import JointState
        from std_srvs.srv import SetBool, Trigger

        from ctr_hw_bridge.bridge_node import BridgeNode

        self.ros = ros
        self.links = {b: str(tmp_path / f"grbl_{b}") for b in ("translation", "rotation")}
        self.emus = {b: make_emulator(b, link, **dict((emulator_options or {}).get(b, {})))
                     for b, link in self.links.items()}
        params = [Parameter("translation_port", value=self.links["translation"]),
                  Parameter("rotation_port", value=self.links["rotation"]),
                  Parameter("banner_timeout", value=0.3), Parameter("status_rate", value=20.0),
                  Parameter("reconnect_period", value=0.2), Parameter("watchdog_timeout", value=watchdog),
                  Parameter("homing_timeout", value=20.0),
                  # the emulators power up 3 mm below every switch: a pose GRBL's Z-first homing keeps
                  Parameter("allow_unverified_homing", value=True)]
        params = [p for p in params if p.name not in overrides]
        params += [Parameter(k, value=v) for k, v in overrides.items()]
        from ctr_hw_bridge.bridge_node import BridgeSpinner

        self.node = BridgeNode(context=ros.context, parameter_overrides=params)
        self.spinner = BridgeSpinner(self.node).start()  # as `bridge_node` spins it
        self.client = ros.node("hw_test_client")
        self.JointState = JointState
        self.states: list[tuple[float, list[float]]] = []
        self.diags: list = []
        self.client.create_subscription(JointState, "joint_states",
                                        lambda m: self.states.append((time.monotonic(), list(m.position))), 50)
        self.client.create_subscription(DiagnosticArray, "/diagnostics", self.diags.append, 50)
        self.pub = self.client.create_publisher(JointState, "joint_commands", 50)
        self.srv = {"home": self.client.create_client(Trigger, "home"),
                    "stop": self.client.create_client(Trigger, "stop"),
                    "arm": self.client.create_client(SetBool, "arm")}
        self.Trigger, self.SetBool = Trigger, SetBool
        assert ros.wait_for(lambda: all(b.connected for b in self.node.boards.values()), 10.0)
        assert ros.wait_for(lambda: all(c.service_is_ready() for c in self.srv.values()), 10.0)
        assert ros.wait_for(lambda: self.pub.get_subscription_count() > 0, 10.0)

    def call(self, name: str, data: bool | None = None, timeout: float = 30.0):
        req = self.SetBool.Request(data=data) if name == "arm" else self.Trigger.Request()
        fut = self.srv[name].call_async(req)
        assert self.ros.wait_for(fut.done, timeout), f"service {name} timed out"
        return fut.result()

    def command(self, q, names=None, stamp=None) -> None:
        msg = self.JointState()
        msg.name = list(names or NAMES)
        msg.position = [float(v) for v in q]
        if stamp is not None:
            msg.header.stamp = stamp
        self.pub.publish(msg)

    @contextlib.contextmanager
    def streaming(self, q, period: float = 0.02):
        """Publish q every `period` seconds (a 50 Hz command stream) for the duration of the block."""
        stop = threading.Event()

        def run() -> None:
            while not stop.is_set():
                self.command(q)
                time.sleep(period)

        th = threading.Thread(target=run, daemon=True)
        th.start()
        try:
            yield
        finally:
            stop.set()
            th.join()

    def home_and_arm(self) -> None:
        r = self.call("home")
        assert r.success, r.message
        r = self.call("arm", True)
        assert r.success, r.message

    def latest(self, after: float = 0.0):
        for t, q in reversed(self.states):
            if t > after:
                return np.array(q)
        return None

    def assert_no_overrun(self) -> None:
        for b, pe in self.emus.items():
            assert pe.emulator.overruns == 0, f"{b}: receive buffer overrun"
            assert pe.emulator.max_rx_used <= 127

    def assert_sent_lines_feasible(self) -> None:
        """Every motion line any emulator received stays inside the constraints (both boards)."""
        for b, pe in self.emus.items():
            for line in pe.emulator.lines_received:
                if "G1" not in line:
                    continue
                axes = {a: float(v) for a, v in re.findall(r"([XYZ])(-?[0-9.]+)", line)}
                q = ROBOT.home_configuration.copy()
                for j in MAPPING.board_joints(b):
                    q[j.index] = j.to_joint(axes[j.axis])
                assert is_feasible(ROBOT, q), (b, line)

    def close(self) -> None:
        self.node.shutting_down = True
        for b in self.node.boards.values():
            b.shutdown()
        self.spinner.stop()
        self.node.destroy_node()
        for pe in self.emus.values():
            pe.close()


@pytest.fixture(name="rig")
def rig_fixture(ros, tmp_path):
    r = Rig(ros, tmp_path)
    try:
        yield r
    finally:
        r.close()


def mid_config() -> np.ndarray:
    # exposed lengths 60 / 30 / 12 mm, rotations 0
    return np.array([0.060 - ROBOT.lengths[0], 0.030 - ROBOT.lengths[1], 0.012 - ROBOT.lengths[2], 0.0, 0.0, 0.0])


@contextlib.contextmanager
def tracked_plant(ros, tmp_path, rotation, translation, seed: int, probe_name: str, on_true=None, **sensor):
    """A ±20 % perturbed sim_node whose true tip (remapped to true_tip_pose) drives an Aurora emulator on a pty,
    and the registration file tracker_node needs (tmp_path/reg.yaml); yields (emulator, port link, probe node).

    rotation, translation: the field generator's placement (ctr_base -> tracker); on_true(msg): also called
    with every true tip; sensor: AuroraEmulator options (rate, ...). The pty is closed on exit."""
    from geometry_msgs.msg import PoseStamped
    from rclpy.parameter import Parameter

    from ctr_hw_bridge import registration
    from ctr_hw_bridge.aurora_emulator import AuroraEmulator, SensorModel
    from ctr_sim.sim_node import SimNode

    inv = rotation.inv()
    registration.save(registration.Registration(inv, -inv.apply(translation)), tmp_path / "reg.yaml")
    em = AuroraEmulator(SensorModel(noise_mm=0.25), base_to_tracker=(rotation, translation), seed=seed, **sensor)
    link = str(tmp_path / "aurora")
    pty = PtyEmulator(em, link=link)
    try:
        ros.add(SimNode(context=ros.context, cli_args=["--ros-args", "-r", "tip_pose:=true_tip_pose"],
                        parameter_overrides=[Parameter("perturb", value=0.2), Parameter("perturb_seed", value=1)]))
        probe = ros.node(probe_name)

        def forward(m: PoseStamped) -> None:
            p, o = m.pose.position, m.pose.orientation
            em.set_tip((p.x, p.y, p.z), (o.x, o.y, o.z, o.w))
            if on_true is not None:
                on_true(m)

        probe.create_subscription(PoseStamped, "true_tip_pose", forward, 50)
        yield em, link, probe
    finally:
        pty.close()
