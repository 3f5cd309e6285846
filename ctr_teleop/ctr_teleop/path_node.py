"""`path_node`: scripted targets — line, circle (the thesis presets) or a waypoint file — at a given speed."""

from __future__ import annotations

from rclpy.node import Node

from ctr_description import Robot
from ctr_description.node_params import ParameterError, declare
from ctr_description.node_runtime import run_node
from ctr_description.ros_common import OK, WARN

from .paths import Path3D, PathError, load_waypoints, thesis_presets
from .target_output import TargetOutput


def make_path(spec: str, speed: float, loop: bool, units: str = "m", robot: Robot | None = None,
              model: str | None = None) -> Path3D:
    """A preset name ('line', 'circle'; placed for `robot` and `model`, see thesis_presets) or a waypoint
    file -> Path3D."""
    presets = thesis_presets(robot, model)
    if spec in presets:
        pre = presets[spec]
        return Path3D(pre.points, speed if speed > 0 else pre.speed, loop, spec)
    return load_waypoints(spec, speed, loop, units)


class PathNode(Node):
    def __init__(self, **kwargs):
        super().__init__("ctr_path", **kwargs)
        self.out = TargetOutput(self)
        p = {
            "path": declare(self, "path", "circle",
                            description="'line', 'circle' (thesis presets; placed in the workspace of `model`) "
                                        "or a waypoint file"),
            "speed": declare(self, "speed", 0.005, minimum=0.0, maximum=1.0,
                             description="path speed (m/s); 0: the preset's own"),
            "loop": declare(self, "loop", False, description="start over at the end"),
            "rate": declare(self, "rate", 100.0, positive=True, maximum=1000.0, description="target rate (Hz)"),
            "start_delay": declare(self, "start_delay", 1.0, minimum=0.0, maximum=3600.0,
                                   description="wait before the path starts (s)"),
            "units": declare(self, "units", "m", choices=("m", "mm"), description="units of a waypoint file"),
            "wait_for_subscribers": declare(
                self, "wait_for_subscribers", 1, minimum=0, maximum=100,
                description="the path's clock starts once `target` has this many matched subscriptions (0: at "
                            "once); until then the first point is held"),
        }
        try:
            self.path = make_path(p["path"], p["speed"], p["loop"], p["units"], self.out.robot, self.out.model)
        except PathError as exc:
            raise ParameterError("path", p["path"], str(exc)) from None
        outside = ~self.out.workspace.contains(self.path.points)
        if outside.any():
            self.out.report(WARN, f"{int(outside.sum())} of {len(outside)} path points are outside the reachable "
                            "workspace" + ("; they will be clamped" if self.out.clamp_enabled else ""))
        self.start_delay = p["start_delay"]
        self.out.clamp(self.path.at(0.0))  # compiles the workspace clamp now, not in the first tick
        # the path's clock starts at the first tick: start-up work after construction (the executor, a
        # process's first spin) must not eat the start delay; measured in a fresh path_node process, the
        # first target was 0.7 s along the path (3.5 mm from its start at 5 mm/s)
        self.t0 = None
        # DDS discovery takes from milliseconds to over a second: a path started before the controller had
        # matched lost its start unseen (measured over three processes: the policy's first target 4.7 mm along
        # the line, 0.94 s of it, a jump it planned for while the target ran on; 1 of 5 runs)
        self.wait_for = p["wait_for_subscribers"]
        self.waiting_reported = False
        self.done = False
        self.create_timer(1.0 / p["rate"], self.on_tick)
        self.get_logger().info(f"path '{self.path.name}': {self.path.length * 1e3:.1f} mm at "
                               f"{self.path.speed * 1e3:g} mm/s ({self.path.duration:.1f} s), loop={self.path.loop}")

    def elapsed(self) -> float:
        """Seconds along the path; negative during the start delay and until the clock starts (the first tick
        with `wait_for_subscribers` matched)."""
        if self.t0 is None:
            return -self.start_delay
        return (self.get_clock().now() - self.t0).nanoseconds * 1e-9 - self.start_delay

    def on_tick(self) -> None:
        if self.t0 is None:
            matched = self.out.pub.get_subscription_count()
            if matched < self.wait_for:
                if not self.waiting_reported:
                    self.waiting_reported = True
                    self.get_logger().info(f"holding the path's first point until `target` has {self.wait_for} "
                                           f"subscriber(s) ({matched} now)")
                self.out.publish(self.out.clamp(self.path.at(0.0)))
                return
            self.t0 = self.get_clock().now()
        t = self.elapsed()
        self.out.publish(self.out.clamp(self.path.at(max(t, 0.0))))
        if not self.done and not self.path.loop and t > self.path.duration:
            self.done = True
            self.out.report(OK, f"path '{self.path.name}' finished; holding its end point")


def main(args=None) -> None:
    run_node(PathNode, args)


if __name__ == "__main__":
    main()
