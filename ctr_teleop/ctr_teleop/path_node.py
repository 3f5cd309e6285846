"""`path_node`: scripted targets — line, circle (the thesis presets) or a waypoint file — at a given speed."""

from __future__ import annotations

from rclpy.node import Node

from ctr_description.ros_common import OK, WARN
from ctr_sim.node_params import NodeConfigError, run_node

from .paths import Path3D, PathError, load_waypoints, thesis_presets
from .target_output import TargetOutput


def make_path(spec: str, speed: float, loop: bool, units: str = "m") -> Path3D:
    """A preset name ('line', 'circle') or a waypoint file path -> Path3D."""
    presets = thesis_presets()
    if spec in presets:
        pre = presets[spec]
        return Path3D(pre.points, speed if speed > 0 else pre.speed, loop, spec)
    return load_waypoints(spec, speed, loop, units)


class PathNode(Node):
    def __init__(self, **kwargs):
        super().__init__("ctr_path", **kwargs)
        self.out = TargetOutput(self)
        p = {k: self.declare_parameter(k, v).value for k, v in {
            "path": "circle", "speed": 0.005, "loop": False, "rate": 100.0, "start_delay": 1.0,
            "units": "m"}.items()}
        try:
            self.path = make_path(p["path"], float(p["speed"]), bool(p["loop"]), p["units"])
        except PathError as exc:
            raise NodeConfigError(f"path_node parameter path={p['path']!r}: {exc}") from None
        if not p["rate"] > 0:
            raise NodeConfigError(f"path_node parameter rate={p['rate']}: must be > 0")
        outside = ~self.out.workspace.contains(self.path.points)
        if outside.any():
            self.out.report(WARN, f"{int(outside.sum())} of {len(outside)} path points are outside the reachable "
                            "workspace" + ("; they will be clamped" if self.out.clamp_enabled else ""))
        self.start_delay = float(p["start_delay"])
        self.t0 = self.get_clock().now()
        self.done = False
        self.create_timer(1.0 / float(p["rate"]), self.on_tick)
        self.get_logger().info(f"path '{self.path.name}': {self.path.length * 1e3:.1f} mm at "
                               f"{self.path.speed * 1e3:g} mm/s ({self.path.duration:.1f} s), loop={self.path.loop}")

    def elapsed(self) -> float:
        return (self.get_clock().now() - self.t0).nanoseconds * 1e-9 - self.start_delay

    def on_tick(self) -> None:
        t = self.elapsed()
        self.out.publish(self.out.clamp(self.path.at(max(t, 0.0))))
        if not self.done and not self.path.loop and t > self.path.duration:
            self.done = True
            self.out.report(OK, f"path '{self.path.name}' finished; holding its end point")


def main(args=None) -> None:
    run_node(PathNode, args)


if __name__ == "__main__":
    main()
