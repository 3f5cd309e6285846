"""Shared node start-up and parameters: typed declaration, one-line errors, read-only refusal, the loopback rule."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from rclpy.parameter import Parameter

from ctr_description.node_params import NodeConfigError, ParameterError, ParamSpec, declare
from ctr_description.node_runtime import loopback_env, loopback_problem, require_loopback

BIN = Path(sys.executable).parent


def _node(ros, name="params_probe", **overrides):
    from rclpy.node import Node

    node = Node(name, context=ros.context, parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()])
    return ros.add(node)


def test_integer_accepted_for_a_float_and_bad_values_give_one_line(ros):
    node = _node(ros, rate=50, bad=math.inf, neg=-1, word="x", lst=[1, 2, 3], nan=math.nan)
    assert declare(node, "rate", 100.0, positive=True, description="Hz") == 50.0
    assert isinstance(node.get_parameter("rate").value, int)  # users type rate:=50
    assert declare(node, "lst", [0.0], lengths=(1, 3), description="") == [1.0, 2.0, 3.0]
    with pytest.raises(ParameterError) as e:
        declare(node, "bad", 1.0, positive=True, description="")
    assert str(e.value) == "parameter bad=inf: must be a finite number > 0"
    with pytest.raises(ParameterError, match=r"^parameter nan=nan: must be a finite number >= 0$"):
        declare(node, "nan", 1.0, minimum=0.0, description="")
    with pytest.raises(ParameterError, match=r"^parameter neg=-1: must be an integer >= 1$"):
        declare(node, "neg", 3, minimum=1, description="")
    with pytest.raises(ParameterError, match=r"^parameter word='x': must be one of \['a', 'b'\]$"):
        declare(node, "word", "a", choices=("a", "b"), description="")
    assert issubclass(ParameterError, NodeConfigError)


def test_descriptor_is_read_only_and_run_time_changes_are_refused_or_applied(ros):
    node = _node(ros)
    declare(node, "fixed", 1.0, positive=True, description="not applied at run time")
    seen = []
    declare(node, "live", 1.0, positive=True, maximum=10.0, description="applied", on_change=seen.append)
    d = node.describe_parameter("fixed")
    assert d.read_only and d.description == "not applied at run time"
    assert "finite number > 0" in d.additional_constraints
    assert d.floating_point_range and d.floating_point_range[0].from_value == 0.0
    assert not node.set_parameters([Parameter("fixed", value=2.0)])[0].successful
    assert not node.set_parameters([Parameter("live", value=math.inf)])[0].successful  # the descriptor's range
    res = node.set_parameters([Parameter("live", value=0.0)])[0]  # in the range, but not > 0
    assert not res.successful and res.reason == "parameter live=0.0: must be a finite number > 0 and <= 10"
    assert not seen
    assert node.set_parameters([Parameter("live", value=3)])[0].successful
    assert seen == [3.0]


def test_rules_in_words():
    assert ParamSpec("r", "float", positive=True, maximum=10).rule() == "a finite number > 0 and <= 10"
    assert ParamSpec("r", "float", minimum=0, maximum=1).rule() == "a finite number in [0, 1]"
    assert (ParamSpec("v", "float_list", minimum=0, lengths=(1, 3)).rule()
            == "a list of finite numbers >= 0 (1 or 3 of them)")
    with pytest.raises(ParameterError, match="got 4 values"):
        ParamSpec("v", "float_list", lengths=(1, 3)).check([1, 2, 3, 4])
    with pytest.raises(ParameterError, match=r"\.\.\. \(100 items\)"):  # long inputs are never quoted whole
        ParamSpec("v", "float_list").check([math.inf] * 100)


def test_loopback_rule():
    good = loopback_env(require=True)
    assert loopback_problem(good) is None
    require_loopback(good)
    localhost = {**good, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}  # binds 0.0.0.0 and the LAN address
    assert "ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST'" in loopback_problem(localhost)
    assert "FASTRTPS_DEFAULT_PROFILES_FILE" in loopback_problem({**good, "FASTRTPS_DEFAULT_PROFILES_FILE": "/nope.xml"})
    assert "ROS_STATIC_PEERS" in loopback_problem({**good, "ROS_STATIC_PEERS": "10.0.0.2"})
    with pytest.raises(NodeConfigError, match="refusing to start"):
        require_loopback({**good, "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"})
    require_loopback({"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"})  # a robot network: no CTR_REQUIRE_LOOPBACK
    assert os.environ["CTR_REQUIRE_LOOPBACK"] == "1" and loopback_problem() is None  # the suite runs on loopback
    assert Path(good["FASTRTPS_DEFAULT_PROFILES_FILE"]).is_file()


def _own_udp_sockets() -> list[tuple[str, int]]:
    """(local IPv4 address, port) of every UDP socket this process holds (from /proc)."""
    inodes = set()
    for fd in os.listdir("/proc/self/fd"):
        try:
            target = os.readlink(f"/proc/self/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    out = []
    for table in ("/proc/net/udp", "/proc/net/udp6"):
        with open(table) as f:
            next(f)
            for line in f:
                cols = line.split()
                if cols[9] in inodes:
                    addr, port = cols[1].split(":")
                    if len(addr) == 8:
                        ip = ".".join(str(int(addr[i:i + 2], 16)) for i in (6, 4, 2, 0))
                    else:
                        ip = "ipv6:" + addr
                    out.append((ip, int(port, 16)))
    return out


@pytest.mark.skipif(not Path("/proc/net/udp").is_file(), reason="needs Linux /proc")
def test_dds_sockets_bind_loopback_only(ros):
    """With the suite's loopback profile no DDS socket binds 0.0.0.0 or an external interface."""
    node = _node(ros, "socket_probe")
    from std_msgs.msg import String

    got = []
    node.create_subscription(String, "socket_probe_topic", got.append, 10)
    pub = node.create_publisher(String, "socket_probe_topic", 10)
    assert ros.wait_for(lambda: pub.get_subscription_count() >= 1)
    pub.publish(String(data="x"))
    assert ros.wait_for(lambda: got)
    socks = _own_udp_sockets()
    assert socks and all(ip == "127.0.0.1" for ip, _ in socks), socks


def _run(args: list[str], env: dict[str, str], timeout: float = 60) -> subprocess.Popen:
    return subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_bad_start_up_gives_one_line_and_exit_2(ros_env, tmp_path):
    """The executables (run_node, gui_node) print one `error:` line, exit 2, no traceback; run in parallel."""
    garbage = tmp_path / "garbage_policy"
    garbage.mkdir()
    (garbage / "config.yaml").write_text("algo: ppo\nenv: {}\n")
    (garbage / "model.zip").write_bytes(os.urandom(2000))
    not_loopback = {**ros_env, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    cases = [
        (["sim_node", "-p", "rate:=.inf"], ros_env, "parameter rate=inf: must be a finite number > 0"),
        (["policy_node", "-p", f"policy:={garbage}"], ros_env, "parameter policy="),
        (["haptic_node", "-p", "robot:=nonexistent"], ros_env, "parameter robot='nonexistent': no built-in robot"),
        (["gui_node", "-p", "max_rate:=0"], ros_env, "parameter max_rate=0: must be a finite number > 0"),
        (["fk_node"], not_loopback, "refusing to start: CTR_REQUIRE_LOOPBACK=1"),
        (["path_node"], {**ros_env, "CTR_EXECUTOR": "multi"}, "CTR_EXECUTOR='multi' is not an executor"),
    ]
    procs = [(_run([str(BIN / exe), "--ros-args", *rest], env), want) for (exe, *rest), env, want in cases]
    for proc, want in procs:
        out, err = proc.communicate(timeout=90)
        lines = [ln for ln in (out + err).splitlines() if ln.strip()]
        assert proc.returncode == 2, (want, out, err)
        assert "Traceback" not in out + err and [ln for ln in lines if ln.startswith("error: ")] == lines[-1:], lines
        assert want in lines[-1], (want, lines)


def _bad_files(tmp: Path) -> dict[str, str]:
    """Robot and policy files that must be refused with one line."""
    (tmp / "robot.bin").write_bytes(bytes(range(256)) * 8)
    bomb = "a: &a [lol, lol, lol, lol, lol, lol, lol, lol, lol]\n" + "".join(
        f"{c}: &{c} [{', '.join([f'*{p}'] * 9)}]\n" for p, c in zip("abcdefgh", "bcdefghi", strict=True))
    (tmp / "bomb.yaml").write_text(bomb)
    for name, cfg in (("malformed", "algo: [ppo\n"), ("listy", "- algo\n- ppo\n")):
        (tmp / name).mkdir()
        (tmp / name / "config.yaml").write_text(cfg)
    (tmp / "garbage.pth").write_bytes(os.urandom(500))
    return {k: str(tmp / k) for k in ("robot.bin", "bomb.yaml", "malformed", "listy", "garbage.pth")}


NODE_CASES = [
    ("sim", {"rate": math.inf}, "parameter rate=inf: must be a finite number > 0"),
    ("sim", {"backbone_rate": 0.0}, "parameter backbone_rate=0.0: must be a finite number > 0"),
    ("sim", {"backbone_points": 0}, "parameter backbone_points=0: must be an integer in [2, 10000]"),
    ("sim", {"max_translation_speed": [math.inf]}, "parameter max_translation_speed=[inf]: must be a list of finite"),
    ("sim", {"robot": "robot.bin"}, "not a text (UTF-8) file"),
    ("sim", {"robot": "bomb.yaml"}, "YAML anchors are not allowed"),
    ("sim", {"robot": "nonexistent"}, "parameter robot='nonexistent': no built-in robot of that name"),
    ("fk", {"backbone_points": 1}, "parameter backbone_points=1"),
    ("policy", {"step_limit": -1}, "parameter step_limit=-1: must be an integer >= 1"),
    ("policy", {"stale_timeout": math.inf}, "parameter stale_timeout=inf: must be a finite number > 0"),
    ("policy", {"rate": math.inf}, "parameter rate=inf"),
    ("policy", {"stability_ensemble": 0}, "parameter stability_ensemble=0: must be an integer in [1, 64]"),
    ("policy", {"robot": "nonexistent"}, "parameter robot='nonexistent'"),
    ("policy", {"policy": "garbage.pth"}, "not a training output folder"),
    ("policy", {"policy": "malformed"}, "config.yaml: not valid YAML"),
    ("policy", {"policy": "listy"}, "config.yaml: must be a mapping"),
    ("haptic", {"rate": math.inf}, "parameter rate=inf"),
    ("haptic", {"axis_map": [1.0] * 9}, "parameter axis_map=[1.0, 1.0"),
    ("spacemouse", {"deadband": -1.0}, "parameter deadband=-1.0: must be a finite number in [0, 1]"),
    ("keyboard", {"rate": 0}, "parameter rate=0"),
    ("path", {"rate": math.nan}, "parameter rate=nan"),
    ("record", {"queue_depth": 0}, "parameter queue_depth=0"),
    ("gui", {"keepalive_period": -1.0}, "parameter keepalive_period=-1.0"),
]


def _factory(kind: str):
    if kind == "sim":
        from ctr_sim.sim_node import SimNode as cls
    elif kind == "fk":
        from ctr_sim.fk_node import FkNode as cls
    elif kind == "policy":
        from ctr_policy.policy_node import PolicyNode as cls
    elif kind == "haptic":
        from ctr_teleop.haptic_node import HapticNode as cls
    elif kind == "spacemouse":
        from ctr_teleop.spacemouse_node import SpacemouseNode as cls
    elif kind == "keyboard":
        from ctr_teleop.keyboard_node import KeyboardNode as cls
    elif kind == "path":
        from ctr_teleop.path_node import PathNode as cls
    elif kind == "record":
        from ctr_teleop.record_node import RecordNode as cls
    else:
        from ctr_gui.gui_node import gui_node_class

        cls = gui_node_class()
    return cls


def test_every_node_rejects_bad_parameters_with_one_line(ros, tmp_path):
    files = _bad_files(tmp_path)
    for kind, params, want in NODE_CASES:
        over = [Parameter(k, value=files.get(v, v) if isinstance(v, str) else v) for k, v in params.items()]
        if kind == "policy" and "policy" not in params:
            over.append(Parameter("policy", value="dls"))
        with pytest.raises(NodeConfigError) as e:
            _factory(kind)(context=ros.context, parameter_overrides=over)
        text = str(e.value)
        assert want in text and "\n" not in text and len(text) < 600, (kind, params, text)


def test_integer_rates_start_the_nodes(ros):
    from ctr_policy.policy_node import PolicyNode
    from ctr_sim.sim_node import SimNode

    sim = ros.add(SimNode(context=ros.context, parameter_overrides=[Parameter("rate", value=50),
                                                                     Parameter("backbone_rate", value=5)]))
    assert sim.dt == pytest.approx(0.02) and sim._backbone_every == 10
    pol = ros.add(PolicyNode(context=ros.context, parameter_overrides=[
        Parameter("policy", value="dls"), Parameter("rate", value=20), Parameter("stale_timeout", value=1)]))
    assert pol.period == pytest.approx(0.05) and pol.p["stale_timeout"] == 1.0
    assert not pol.set_parameters([Parameter("rate", value=10.0)])[0].successful  # not applied: refused


def test_settle_heap_freezes_what_start_up_made():
    """In a process of its own (it would freeze the test run's heap): after settle_heap the start-up
    objects are in the collector's permanent generation, and a full collection no longer scans them."""
    import subprocess
    import sys

    code = ("import gc, time, numpy, rclpy; from ctr_description.node_runtime import settle_heap\n"
            "gc.collect(); t0 = time.perf_counter(); gc.collect(); before = time.perf_counter() - t0\n"
            "settle_heap(); frozen = gc.get_freeze_count()\n"
            "t0 = time.perf_counter(); gc.collect(); after = time.perf_counter() - t0\n"
            "print(frozen, before, after)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    frozen, before, after = out.stdout.split()
    assert int(frozen) > 10_000
    assert float(after) < float(before)


def test_executor_kind_is_the_node_default_unless_the_environment_names_one():
    from ctr_description.node_params import NodeConfigError
    from ctr_description.node_runtime import executor_kind, make_executor

    assert executor_kind("single", {}) == "single"
    assert executor_kind("events", {"CTR_EXECUTOR": " "}) == "events"
    assert executor_kind("events", {"CTR_EXECUTOR": "single"}) == "single"
    with pytest.raises(NodeConfigError, match="CTR_EXECUTOR='Events' is not an executor; use one of events, single"):
        executor_kind("single", {"CTR_EXECUTOR": "Events"})
    with pytest.raises(ValueError, match="executor must be one of"):
        make_executor("multi")


@pytest.mark.parametrize("executor", ["events", "single"])
def test_a_node_process_spins_its_timers_on_either_executor(ros, ros_env, executor):
    """run_node on CTR_EXECUTOR's executor: sim_node publishes its tip at its rate (EventsExecutor.spin()
    alone fires no timers in rclpy 7.1), and Ctrl-C ends it with exit 0 and no traceback."""
    from geometry_msgs.msg import PoseStamped

    node = _node(ros, f"tip_probe_{executor}")
    got: list = []
    node.create_subscription(PoseStamped, f"probe_{executor}/tip_pose", got.append, 100)
    proc = _run([str(BIN / "sim_node"), "--ros-args", "-r", f"__ns:=/probe_{executor}", "-p", "rate:=50.0"],
                {**ros_env, "CTR_EXECUTOR": executor})
    try:
        assert ros.wait_for(lambda: len(got) >= 5, timeout=60), (executor, len(got))
        n0, t0 = len(got), time.monotonic()
        time.sleep(2.0)
        rate = (len(got) - n0) / (time.monotonic() - t0)
        assert rate > 25.0, (executor, rate)  # 50 Hz asked; a spin that runs no timers publishes nothing
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            out, err = proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = proc.communicate()
            pytest.fail(f"sim_node on {executor} ignored Ctrl-C for 30 s")
    assert proc.returncode == 0 and "Traceback" not in out + err, (proc.returncode, err)
