"""Start-up of every node of the stack: the loopback rule, and spinning one node with one-line config errors.

Loopback rule: when `CTR_REQUIRE_LOOPBACK=1` (the Makefile, the test suite, the benches and the
demos set it), a node refuses to start unless DDS is confined to this host, which means all of:
`ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT` (rmw_fastrtps then applies the profile as it is;
with LOCALHOST it adds a UDPv4 transport of its own that binds 0.0.0.0 and the external
interfaces), `FASTRTPS_DEFAULT_PROFILES_FILE` naming an existing Fast DDS profile (the stack's:
`loopback_profile()`, every socket bound to 127.0.0.1), `RMW_IMPLEMENTATION` unset or
rmw_fastrtps_cpp, and no `ROS_STATIC_PEERS`. `loopback_env()` gives exactly these settings.
Without `CTR_REQUIRE_LOOPBACK` nothing is checked (a robot network).

Importing this module changes nothing and does not import rclpy.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Mapping, MutableMapping
from importlib import resources
from pathlib import Path
from typing import Any

from .node_params import NodeConfigError

REQUIRE_LOOPBACK_VAR = "CTR_REQUIRE_LOOPBACK"
RANGE_VAR = "ROS_AUTOMATIC_DISCOVERY_RANGE"
PROFILE_VARS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")  # Fast DDS 2.x, 3.x
LOOPBACK_RANGE = "SYSTEM_DEFAULT"
EXIT_CONFIG = 2  # exit status of a node that cannot start with its configuration


def loopback_profile() -> Path:
    """Path of the stack's Fast DDS profile that binds every socket to 127.0.0.1."""
    return Path(str(resources.files("ctr_description") / "dds" / "fastdds_localhost.xml"))


def loopback_env(require: bool = True) -> dict[str, str]:
    """Environment variables that confine DDS to loopback (and, with `require`, make nodes insist on it)."""
    profile = str(loopback_profile())
    env = {RANGE_VAR: LOOPBACK_RANGE, PROFILE_VARS[0]: profile, PROFILE_VARS[1]: profile}
    if require:
        env[REQUIRE_LOOPBACK_VAR] = "1"
    return env


def use_loopback(environ: MutableMapping[str, str] | None = None) -> None:
    """For demos and benches (call before rclpy starts): default every loopback setting not already set."""
    env = os.environ if environ is None else environ
    for key, value in loopback_env(require=False).items():
        env.setdefault(key, value)


def loopback_problem(environ: Mapping[str, str] | None = None) -> str | None:
    """Why `environ` does not confine DDS to loopback, or None if it does."""
    env = os.environ if environ is None else environ
    problems = []
    if env.get(RANGE_VAR, "") != LOOPBACK_RANGE:
        problems.append(f"{RANGE_VAR}={env.get(RANGE_VAR, '')!r} (want {LOOPBACK_RANGE!r})")
    profile = env.get(PROFILE_VARS[0], "")
    if not profile or not Path(profile).is_file():
        problems.append(f"{PROFILE_VARS[0]}={profile!r} is not a Fast DDS profile file "
                        f"(want {str(loopback_profile())!r})")
    if env.get("RMW_IMPLEMENTATION", "") not in ("", "rmw_fastrtps_cpp"):
        problems.append(f"RMW_IMPLEMENTATION={env['RMW_IMPLEMENTATION']!r} (the loopback profile is for Fast DDS)")
    if env.get("ROS_STATIC_PEERS", ""):
        problems.append(f"ROS_STATIC_PEERS={env['ROS_STATIC_PEERS']!r} is set")
    return "; ".join(problems) or None


def require_loopback(environ: Mapping[str, str] | None = None) -> None:
    """Raise NodeConfigError if CTR_REQUIRE_LOOPBACK=1 and DDS is not confined to loopback."""
    env = os.environ if environ is None else environ
    if env.get(REQUIRE_LOOPBACK_VAR, "") not in ("1", "true", "yes"):
        return
    problem = loopback_problem(env)
    if problem:
        raise NodeConfigError(f"refusing to start: {REQUIRE_LOOPBACK_VAR}=1 but DDS is not confined to loopback: "
                              f"{problem} (set them as ctr_description.node_runtime.loopback_env() says)")


def config_exit(exc: BaseException | str) -> None:
    """Print the one-line `error: ...` for a configuration error and exit with status 2."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    print(f"error: {text}", file=sys.stderr, flush=True)
    raise SystemExit(EXIT_CONFIG) from None


def start_node(factory: Callable[[], Any], args: list[str] | None = None):
    """rclpy.init and build the node; on a configuration error print one line and exit 2 (no traceback)."""
    try:
        require_loopback()
    except NodeConfigError as exc:
        config_exit(exc)
    import rclpy
    from rclpy.exceptions import ParameterException

    try:
        rclpy.init(args=args)
    except Exception as exc:  # unparsable --ros-args (a malformed -p value, a missing params file)
        config_exit(f"cannot start: {exc}")
    try:
        return factory()
    except (NodeConfigError, ParameterException) as exc:
        rclpy.try_shutdown()
        config_exit(exc)


def settle_heap() -> None:
    """Move everything start-up made (torch, numba, rclpy, the models) to the permanent generation of
    Python's garbage collector (`gc.freeze`), so that its full collections, 15-150 ms each in a demo
    process, no longer scan it while the node runs at 100 Hz."""
    import gc

    gc.collect()
    gc.freeze()


EXECUTORS = ("events", "single")  # rclpy executors a node (or the demo's one process) can spin with
EXECUTOR_VAR = "CTR_EXECUTOR"  # overrides the executor every node started by run_node spins with


def make_executor(kind: str, context: Any = None):
    """An rclpy executor: 'events' is rclpy's C++ EventsExecutor (Jazzy, `rclpy.experimental`), whose
    callbacks cost far less than the SingleThreadedExecutor's ('single'); the 100 Hz control loop's
    nodes spin with it (docs/plant_and_model.md, "The demo's executor"). It does not support guard
    conditions, and a node removed from it keeps its timers until its next update, so a node is
    destroyed only after the executor shuts down."""
    if kind not in EXECUTORS:
        raise ValueError(f"executor must be one of {EXECUTORS}, got {kind!r}")
    if kind == "events":
        from rclpy.experimental.events_executor import EventsExecutor

        return EventsExecutor(context=context)
    from rclpy.executors import SingleThreadedExecutor

    return SingleThreadedExecutor(context=context)


def executor_kind(default: str, env: Mapping[str, str] | None = None) -> str:
    """The executor a node spins with: `CTR_EXECUTOR` if set (checked), else the node's default."""
    kind = (os.environ if env is None else env).get(EXECUTOR_VAR, "").strip() or default
    if kind not in EXECUTORS:
        raise NodeConfigError(f"{EXECUTOR_VAR}={kind!r} is not an executor; use one of {', '.join(EXECUTORS)}")
    return kind


def run_node(factory: Callable[[], Any], args: list[str] | None = None,
             done: Callable[[Any], bool] | None = None, executor: str = "single") -> None:
    """Spin one node until Ctrl-C (or until `done(node)`); a configuration error exits 2 with one line.
    executor: 'single' or 'events' (`make_executor`), unless `CTR_EXECUTOR` says otherwise."""
    import rclpy
    from rclpy.executors import ExternalShutdownException

    try:
        kind = executor_kind(executor)
    except NodeConfigError as exc:
        config_exit(exc)
    node = start_node(factory, args)
    ex = make_executor(kind, node.context)
    ex.add_node(node)
    settle_heap()
    try:
        # spin_once in a loop, never ex.spin(): rclpy 7.1's EventsExecutor.spin() fires no timers
        # (measured: no tick of a 100 Hz timer in 4 s, while spin_once ran all 300 in 3 s).
        while rclpy.ok(context=node.context) and not (done is not None and done(node)):
            ex.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        if rclpy.ok(context=node.context):
            raise  # a real error while the node runs
        # Ctrl-C shut the context down while the executor waited: rcl then reports the guard condition it
        # invalidated (RCLError "rcl_shutdown() was called"), which is the shutdown asked for, not a failure
    finally:
        ex.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
