"""Qt widgets of the GUI (PySide6): joint sliders, Cartesian panel, live view, main window.

The window holds the pure-core state (`core.CommandState`, `core.Throttle`) and talks to ROS only
through a `Backend` (implemented by `gui_node.GuiNode`); measured data is pushed in with the
`on_*` methods and only ever shown, never fed into the command.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Protocol

import numpy as np
from matplotlib.backends.backend_qtagg import FigureCanvasQTAgg
from matplotlib.figure import Figure
from PySide6.QtCore import Qt, QTimer
from PySide6.QtWidgets import (
    QCheckBox,
    QFrame,
    QGridLayout,
    QGroupBox,
    QHBoxLayout,
    QLabel,
    QLineEdit,
    QMainWindow,
    QPushButton,
    QSizePolicy,
    QSlider,
    QVBoxLayout,
    QWidget,
)

from ctr_description import Robot, constraints

from .core import MM, CommandState, DiagnosticsSummary, InputError, JointAxis, Outcome, Throttle, check_target, reached

COLORS = {"info": "#1b5e20", "warn": "#e65100", "error": "#c62828"}
DIAG_COLORS = {0: "#1b5e20", 1: "#e65100", 2: "#c62828", 3: "#6d4c41"}


class Backend(Protocol):
    """What the window needs from ROS (the node shell implements it)."""

    def publish_command(self, q: np.ndarray) -> None: ...

    def publish_target(self, p: np.ndarray) -> None: ...

    def call_stop(self) -> list[str]: ...

    def call_arm(self, on: bool) -> list[str]: ...

    def arm_services(self) -> list[str]: ...

    def call_calibrate(self) -> list[str]: ...

    def calibrate_services(self) -> list[str]: ...

    def report(self, level: str, text: str) -> None: ...


class JointRow(QWidget):
    """One joint: slider + entry box (mm / deg) + the measured value beside it."""

    def __init__(self, axis: JointAxis, on_slider: Callable[[int, int], None], on_entry: Callable[[int, str], None]):
        super().__init__()
        self.axis = axis
        vertical = axis.kind == "translation"
        self.slider = QSlider(Qt.Orientation.Vertical if vertical else Qt.Orientation.Horizontal)
        self.slider.setObjectName(f"slider_{axis.name}")
        lo, hi = axis.tick_range
        self.slider.setRange(lo, hi)
        self.slider.setSingleStep(10)  # 0.1 mm / 1 deg per arrow key
        self.slider.setPageStep(100)
        self.slider.setTracking(True)
        if vertical:
            self.slider.setMinimumHeight(110)
        else:
            self.slider.setMinimumWidth(220)
        self.slider.valueChanged.connect(lambda t: on_slider(axis.index, t))
        self.entry = QLineEdit()
        self.entry.setObjectName(f"entry_{axis.name}")
        self.entry.setMaximumWidth(80)
        self.entry.setAlignment(Qt.AlignmentFlag.AlignRight)
        self.entry.setToolTip(f"{axis.label} in {axis.unit}, range [{axis.lo:.2f}, {axis.hi:.2f}]; Enter sends")
        self.entry.returnPressed.connect(lambda: on_entry(axis.index, self.entry.text()))
        self.measured = QLabel("measured: —")
        self.measured.setObjectName(f"measured_{axis.name}")
        self.measured.setStyleSheet("color: #555;")
        title = QLabel((axis.title or ("extension (exposed length)" if vertical else "rotation")) + f" [{axis.unit}]")
        rng = QLabel(f"{axis.lo:.1f} … {axis.hi:.1f}")
        rng.setStyleSheet("color: #777; font-size: 9pt;")
        lay = QHBoxLayout(self) if vertical else QVBoxLayout(self)
        lay.setContentsMargins(2, 2, 2, 2)
        side = QVBoxLayout()
        side.addWidget(title)
        row = QHBoxLayout()
        row.addWidget(self.entry)
        row.addWidget(QLabel(axis.unit))
        row.addStretch(1)
        side.addLayout(row)
        side.addWidget(self.measured)
        side.addWidget(rng)
        if vertical:
            lay.addWidget(self.slider)
            lay.addLayout(side)
        else:
            lay.addWidget(self.slider)
            lay.addLayout(side)

    def show_command(self, value_si: float) -> None:
        """Move slider and entry to an SI value without emitting (display only)."""
        self.slider.blockSignals(True)
        self.slider.setValue(self.axis.to_ticks(value_si))
        self.slider.blockSignals(False)
        self.entry.setText(f"{self.axis.to_display(value_si):.2f}")

    def show_measured(self, value_si: float | None) -> None:
        if value_si is None:
            self.measured.setText("measured: —")
        else:
            self.measured.setText(f"measured: {self.axis.to_display(value_si):.2f} {self.axis.unit}")


class JointPanel(QGroupBox):
    """Per tube a pair of sliders (extension vertical, rotation horizontal), innermost tube on top.

    A robot on an RCM base gets a first row for the base: insertion r (vertical, mm) beside the
    tilts psi, phi and the roll theta (horizontal, deg); `rows` is keyed by the joint's index in q.
    """

    def __init__(self, robot: Robot, state: CommandState, on_slider, on_entry):
        super().__init__("Joints (command)  —  extension = exposed length L+β, rotation α")
        self.rows: dict[int, JointRow] = {}
        grid = QGridLayout(self)
        n, b = robot.n_tubes, robot.n_base_joints
        top = 0
        if b:
            lbl = QLabel("<b>RCM base</b><br>about the<br>remote centre")
            lbl.setAlignment(Qt.AlignmentFlag.AlignCenter)
            rotations = QWidget()
            col = QVBoxLayout(rotations)
            col.setContentsMargins(0, 0, 0, 0)
            for j in range(b):
                self.rows[j] = JointRow(state.axes[j], on_slider, on_entry)
                if j < b - 1:
                    col.addWidget(self.rows[j])
            grid.addWidget(lbl, 0, 0)
            grid.addWidget(self.rows[b - 1], 0, 1)
            grid.addWidget(rotations, 0, 2)
            line = QFrame()
            line.setFrameShape(QFrame.Shape.HLine)
            grid.addWidget(line, 0, 0, 1, 3, Qt.AlignmentFlag.AlignBottom)
            top = 1
        names = {0: "inner", n - 1: "outer"}
        for i in range(n):
            lbl = QLabel(f"<b>Tube {i + 1}</b><br>{names.get(i, 'middle' if n == 3 else '')}")
            lbl.setAlignment(Qt.AlignmentFlag.AlignCenter)
            ext = JointRow(state.axes[b + i], on_slider, on_entry)
            rot = JointRow(state.axes[b + n + i], on_slider, on_entry)
            self.rows[b + i], self.rows[b + n + i] = ext, rot
            grid.addWidget(lbl, top + i, 0)
            grid.addWidget(ext, top + i, 1)
            grid.addWidget(rot, top + i, 2)
            if i < n - 1:
                line = QFrame()
                line.setFrameShape(QFrame.Shape.HLine)
                grid.addWidget(line, top + i, 0, 1, 3, Qt.AlignmentFlag.AlignBottom)

    def show_command(self, q: np.ndarray) -> None:
        for i, row in self.rows.items():
            row.show_command(float(q[i]))

    def show_measured(self, q: np.ndarray | None) -> None:
        for i, row in self.rows.items():
            row.show_measured(None if q is None else float(q[i]))


class CartesianPanel(QGroupBox):
    """x, y, z entry (mm, in the robot's tip frame) with nudge buttons, Send, follow mode and reachability feedback."""

    def __init__(self, on_send: Callable[[str], None], frame: str = "ctr_base"):
        super().__init__(f"Cartesian target ({frame}, mm)")
        self.on_send = on_send
        grid = QGridLayout(self)
        self.entries: list[QLineEdit] = []
        self.nudges: list[tuple[QPushButton, QPushButton]] = []
        for r, axis in enumerate("xyz"):
            e = QLineEdit("0.00")
            e.setObjectName(f"target_{axis}")
            e.setMaximumWidth(90)
            e.setAlignment(Qt.AlignmentFlag.AlignRight)
            e.returnPressed.connect(lambda: self.on_send("entry"))
            e.textEdited.connect(lambda _t: self.follow.isChecked() and self.on_send("follow"))
            minus, plus = QPushButton(f"−{axis}"), QPushButton(f"+{axis}")
            for b, sign in ((minus, -1.0), (plus, 1.0)):
                b.setObjectName(f"nudge_{'m' if sign < 0 else 'p'}{axis}")
                b.setAutoRepeat(True)
                b.setAutoRepeatInterval(50)
                b.setMaximumWidth(44)
                b.clicked.connect(lambda _c=False, k=r, s=sign: self.nudge(k, s))
            grid.addWidget(QLabel(axis), r, 0)
            grid.addWidget(e, r, 1)
            grid.addWidget(minus, r, 2)
            grid.addWidget(plus, r, 3)
            self.entries.append(e)
            self.nudges.append((minus, plus))
        self.step = QLineEdit("1.0")
        self.step.setObjectName("target_step")
        self.step.setMaximumWidth(60)
        grid.addWidget(QLabel("step [mm]"), 0, 4)
        grid.addWidget(self.step, 0, 5)
        self.send = QPushButton("Send target")
        self.send.setObjectName("send_target")
        self.send.clicked.connect(lambda: self.on_send("send"))
        grid.addWidget(self.send, 1, 4, 1, 2)
        self.follow = QCheckBox("follow (stream every edit/nudge)")
        self.follow.setObjectName("follow")
        grid.addWidget(self.follow, 2, 4, 1, 2)
        self.reach = QLabel("workspace: —")
        self.reach.setObjectName("reachability")
        self.reach.setWordWrap(True)
        grid.addWidget(self.reach, 3, 0, 1, 6)

    def texts(self) -> list[str]:
        return [e.text() for e in self.entries]

    def set_point_mm(self, p_mm: np.ndarray) -> None:
        for e, v in zip(self.entries, p_mm, strict=True):
            e.setText(f"{v:.2f}")

    def nudge(self, k: int, sign: float) -> None:
        from .core import parse_number

        try:
            step = parse_number(self.step.text(), "nudge step")
            v = parse_number(self.entries[k].text(), "xyz"[k])
        except InputError as exc:
            self.on_send(f"error:{exc}")
            return
        self.entries[k].setText(f"{v + sign * abs(step):.2f}")
        self.on_send("nudge")


class LiveView(FigureCanvasQTAgg):
    """Backbone, tip and target in three orthogonal projections (x-z, y-z, x-y) of `frame`, in mm.

    The fourth panel is a read-out of tip, target and their distance. A grey cloud of sampled
    reachable tip positions gives the scale of the workspace (display only). In frame `ctr_base`
    the grey square at the origin is the entry port; in frame `rcm` (a robot on an RCM base) the
    origin is the fixed remote centre (a black diamond), and the rigid shaft is drawn from it to
    the moving entry port at the backbone's first point (grey line and square).
    """

    def __init__(self, cloud_m: np.ndarray | None = None, frame: str = "ctr_base"):
        self.frame = frame
        self.fig = Figure(figsize=(7.5, 5.5), dpi=90, layout="constrained")
        super().__init__(self.fig)
        self.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Expanding)
        self.views = [(0, 2, "side view x–z"), (1, 2, "side view y–z"), (0, 1, "end-on view x–y")]
        self.axes = [self.fig.add_subplot(2, 2, k + 1) for k in range(3)]
        self.text_ax = self.fig.add_subplot(2, 2, 4)
        self.text_ax.axis("off")
        self.readout = self.text_ax.text(0.02, 0.95, "", va="top", ha="left", family="monospace", fontsize=9,
                                         transform=self.text_ax.transAxes, animated=True)
        self.backbone_lines, self.tip_marks, self.target_marks = [], [], []
        self.shaft_lines, self.port_marks = [], []  # frame rcm only
        cloud = None if cloud_m is None else np.asarray(cloud_m) * MM
        for ax, (a, b, title) in zip(self.axes, self.views, strict=True):
            ax.set_title(title, fontsize=9)
            ax.set_xlabel(f"{'xyz'[a]} [mm]", fontsize=8)
            ax.set_ylabel(f"{'xyz'[b]} [mm]", fontsize=8)
            ax.tick_params(labelsize=7)
            ax.grid(True, alpha=0.3)
            if cloud is not None and len(cloud):
                ax.plot(cloud[:, a], cloud[:, b], ",", color="0.78", zorder=0)
                lo, hi = cloud.min(axis=0), cloud.max(axis=0)
                pad = 0.05 * max(float(np.max(hi - lo)), 1.0)
                ax.set_xlim(min(lo[a], 0) - pad, max(hi[a], 0) + pad)
                ax.set_ylim(min(lo[b], 0) - pad, max(hi[b], 0) + pad)
            ax.set_aspect("equal", adjustable="box")
            if frame == "rcm":
                ax.plot([0], [0], "D", color="black", ms=5, label="rcm (remote centre)")
                self.shaft_lines.append(ax.plot([], [], "-", color="0.45", lw=3, label="shaft", animated=True)[0])
                self.port_marks.append(ax.plot([], [], "s", color="0.3", ms=4, animated=True)[0])
            else:
                ax.plot([0], [0], "s", color="0.3", ms=4)  # entry port
            self.backbone_lines.append(ax.plot([], [], "-", color="#1565c0", lw=2, label="backbone", animated=True)[0])
            self.tip_marks.append(ax.plot([], [], "o", color="#1565c0", ms=5, label="tip", animated=True)[0])
            self.target_marks.append(ax.plot([], [], "x", color="#c62828", ms=8, mew=2, label="target",
                                             animated=True)[0])
        self.axes[0].legend(loc="lower left", fontsize=7, framealpha=0.6)
        # Blitting: the static figure (axes, cloud) is rendered only on a full draw (show, resize);
        # updates redraw just the moving artists over a saved background (a full draw takes ~0.3 s).
        self._background = None
        self.mpl_connect("draw_event", self._on_draw)
        self.tip: np.ndarray | None = None
        self.target: np.ndarray | None = None
        self._update_readout()
        self.dirty = True

    def _update_readout(self) -> None:
        def fmt(p):
            return "—" if p is None else "(" + ", ".join(f"{v * MM:7.2f}" for v in p) + ") mm"

        lines = [f"frame {self.frame}", "", f"tip    {fmt(self.tip)}", f"target {fmt(self.target)}"]
        if self.tip is not None and self.target is not None:
            lines.append(f"|tip - target| = {np.linalg.norm(self.tip - self.target) * MM:.2f} mm")
        self.readout.set_text("\n".join(lines))

    def set_data(self, backbone: np.ndarray | None, tip: np.ndarray | None, target: np.ndarray | None) -> None:
        """Update the drawn data (all in metres); drawn on the next `redraw`."""
        if backbone is not None and len(backbone):
            for (a, b, _), line in zip(self.views, self.backbone_lines, strict=True):
                line.set_data(backbone[:, a] * MM, backbone[:, b] * MM)
            for (a, b, _), shaft, port in zip(self.views, self.shaft_lines, self.port_marks, strict=False):
                shaft.set_data([0.0, backbone[0, a] * MM], [0.0, backbone[0, b] * MM])  # rcm -> port
                port.set_data([backbone[0, a] * MM], [backbone[0, b] * MM])
        for (a, b, _), tip_m, tgt in zip(self.views, self.tip_marks, self.target_marks, strict=True):
            if tip is not None:
                tip_m.set_data([tip[a] * MM], [tip[b] * MM])
            if target is not None:
                tgt.set_data([target[a] * MM], [target[b] * MM])
        self.tip = tip if tip is not None else self.tip
        self.target = target if target is not None else self.target
        self._update_readout()
        self.dirty = True

    def _artists(self) -> list:
        return [*self.shaft_lines, *self.port_marks, *self.backbone_lines, *self.tip_marks, *self.target_marks,
                self.readout]

    def _on_draw(self, _event) -> None:
        self._background = self.copy_from_bbox(self.fig.bbox)
        for a in self._artists():
            a.axes.draw_artist(a)

    def redraw(self) -> None:
        """Show the latest data: blit the moving artists (full draw only when there is no background yet)."""
        if not self.dirty:
            return
        self.dirty = False
        if self._background is None:
            self.draw_idle()
            return
        self.restore_region(self._background)
        for a in self._artists():
            a.axes.draw_artist(a)
        self.blit(self.fig.bbox)


class MainWindow(QMainWindow):
    """The GUI: joint panel, buttons, Cartesian panel, live view, status bar."""

    def __init__(self, robot: Robot, backend: Backend, max_rate_hz: float = 30.0, workspace_getter=None,
                 view_cloud: np.ndarray | None = None, rng: np.random.Generator | None = None,
                 keepalive_s: float = 0.2, guard=None):
        super().__init__()
        self.robot = robot
        self.backend = backend
        self.state = CommandState(robot, guard=guard)
        self.cmd_throttle: Throttle[np.ndarray] = Throttle(max_rate_hz)
        self.target_throttle: Throttle[np.ndarray] = Throttle(max_rate_hz)
        self.workspace_getter = workspace_getter or (lambda: None)
        self.rng = rng or np.random.default_rng()
        self.diag = DiagnosticsSummary()
        self.measured_q: np.ndarray | None = None
        self.tip: np.ndarray | None = None
        self.backbone: np.ndarray | None = None
        self.target: np.ndarray | None = None
        self._measured_dirty = False
        self._initialised = False
        self.n_published = 0
        # The hardware bridge holds a move when commands stop for its watchdog time (0.5 s), so the
        # last command is repeated every keepalive_s until the measured joints have reached it.
        self.keepalive_s = float(keepalive_s)
        self._last_sent: np.ndarray | None = None
        self._last_sent_t = 0.0
        self.n_keepalive = 0
        self.setWindowTitle(f"CTR slider GUI — {robot.name}")

        self.joints = JointPanel(robot, self.state, self._on_slider, self._on_entry)
        self.cart = CartesianPanel(self._on_target, robot.tip_parent_frame)
        self.view = LiveView(view_cloud, robot.tip_parent_frame)

        buttons = QHBoxLayout()
        self.btn_home = QPushButton("Home")
        self.btn_random = QPushButton("Random feasible pose")
        self.btn_sync = QPushButton("Sync to measured")
        self.btn_sync.setToolTip("copy the measured joint_states into the command (an explicit operator action)")
        self.btn_stop = QPushButton("STOP")
        self.btn_stop.setStyleSheet("background-color: #c62828; color: white; font-weight: bold; padding: 6px 18px;")
        self.btn_arm = QPushButton("Arm")
        self.btn_arm.setCheckable(True)
        self.btn_arm.setEnabled(False)
        self.btn_arm.setToolTip("no 'arm' service (std_srvs/SetBool) found")
        self.btn_calibrate = QPushButton("Calibrate")
        self.btn_calibrate.setEnabled(False)
        self.btn_calibrate.setToolTip("no 'calibrate' service (std_srvs/Trigger; policy_node) found")
        for b, name in ((self.btn_home, "home"), (self.btn_random, "random"), (self.btn_sync, "sync"),
                        (self.btn_stop, "stop"), (self.btn_arm, "arm"), (self.btn_calibrate, "calibrate")):
            b.setObjectName(f"btn_{name}")
            buttons.addWidget(b)
        self.btn_home.clicked.connect(lambda: self._set_all(self.state.home(), "home"))
        self.btn_random.clicked.connect(
            lambda: self._set_all(constraints.sample(robot, 1, self.rng)[0], "random feasible pose"))
        self.btn_sync.clicked.connect(self._sync)
        self.btn_stop.clicked.connect(self._stop)
        self.btn_arm.toggled.connect(self._arm)
        self.btn_calibrate.clicked.connect(self._calibrate)

        left = QVBoxLayout()
        left.addWidget(self.joints)
        left.addLayout(buttons)
        right = QVBoxLayout()
        right.addWidget(self.cart)
        right.addWidget(self.view, 1)
        central = QWidget()
        lay = QHBoxLayout(central)
        lay.addLayout(left, 0)
        lay.addLayout(right, 1)
        self.setCentralWidget(central)

        self.msg = QLabel("ready — nothing is sent until you move a slider or press a button")
        self.msg.setObjectName("gui_message")
        self.diag_label = QLabel("diagnostics: none received")
        self.diag_label.setObjectName("diagnostics")
        self.statusBar().addWidget(self.msg, 1)
        self.statusBar().addPermanentWidget(self.diag_label)
        self.joints.show_command(self.state.q)
        self.resize(1280, 760)

        self.tick_timer = QTimer(self)  # trailing edge of the throttles
        self.tick_timer.timeout.connect(self._poll_throttles)
        self.tick_timer.start(5)
        self.view_timer = QTimer(self)  # measured labels and plots
        self.view_timer.timeout.connect(self._refresh)
        self.view_timer.start(100)

    # --- operator actions ---------------------------------------------------------------------
    def message(self, text: str, level: str = "info") -> None:
        self.msg.setText(text)
        self.msg.setStyleSheet(f"color: {COLORS.get(level, 'black')};")
        if level != "info":
            self.backend.report(level, text)

    def _apply(self, out: Outcome) -> None:
        if out.message:
            self.message(out.message, out.level)
        elif out.accepted:
            self.message("command: " + ", ".join(f"{ax.to_display(out.q[ax.index]):.2f} {ax.unit}"
                                                 for ax in self.state.axes))
        self.joints.show_command(self.state.q)  # also puts a limited slider back at the boundary
        if out.accepted:
            self._submit_command(out.q)

    def _on_slider(self, index: int, ticks: int) -> None:
        self._apply(self.state.set_joint(index, self.state.axes[index].from_ticks(ticks)))

    def _on_entry(self, index: int, text: str) -> None:
        self._apply(self.state.set_joint_display(index, text))

    def _set_all(self, q: np.ndarray, what: str) -> None:
        self._apply(self.state.set_configuration(q, what))

    def _sync(self) -> None:
        if self.measured_q is None:
            self.message("sync: no joint_states received yet", "error")
            return
        self._apply(self.state.set_configuration(self.measured_q, "synced to measured joint_states", measured=True))

    def _stop(self) -> None:
        self.cmd_throttle.reset()
        self.target_throttle.reset()
        self._last_sent = None  # the keep-alive must never resume a stopped move
        self.cart.follow.setChecked(False)
        called = self.backend.call_stop()
        if self.measured_q is not None:  # the next move starts from where the robot stopped
            out = self.state.set_configuration(self.measured_q, "stop", measured=True)
            if out.accepted:
                self.joints.show_command(self.state.q)
        text = f"STOP: called {', '.join(called)}" if called else "STOP: no stop services found (nothing running?)"
        self.message(text + "; follow mode off", "warn" if called else "error")

    def _arm(self, on: bool) -> None:
        if not on:
            self._last_sent = None  # nor send the old target again after a re-arm
        called = self.backend.call_arm(on)
        self.btn_arm.setText("Disarm" if on else "Arm")
        self.message(f"{'arm' if on else 'disarm'}: called {', '.join(called) or 'nothing'}",
                     "info" if called else "error")

    def _calibrate(self) -> None:
        """Ask the policy node for a calibration sweep: it moves the robot itself, so the GUI's own
        commands stop first (as on STOP: no keep-alive, follow mode off) and resume only on a new entry."""
        self.cmd_throttle.reset()
        self.target_throttle.reset()
        self._last_sent = None
        self.cart.follow.setChecked(False)
        called = self.backend.call_calibrate()
        self.message(f"calibrate: called {', '.join(called)}; the policy node moves the robot through its sweep"
                     if called else "calibrate: no calibrate service found (is policy_node running?)",
                     "info" if called else "error")

    def set_calibrate_available(self, names: list[str]) -> None:
        self.btn_calibrate.setEnabled(bool(names))
        self.btn_calibrate.setToolTip(f"calls {', '.join(names)}: a calibration sweep, then the tubes fitted to it"
                                      if names else "no 'calibrate' service (std_srvs/Trigger; policy_node) found")

    def _submit_command(self, q: np.ndarray) -> None:
        out = self.cmd_throttle.submit(q.copy(), time.monotonic())
        if out is not None:
            self._publish_command(out)

    def _publish_command(self, q: np.ndarray) -> None:
        if not constraints.is_feasible(self.robot, q):  # belt and braces: never send an infeasible q
            self.message("internal: refused to publish an infeasible command", "error")
            return
        self.backend.publish_command(q)
        self.n_published += 1
        self._last_sent, self._last_sent_t = q.copy(), time.monotonic()

    def _keepalive_due(self, now: float) -> bool:
        if self.keepalive_s <= 0 or self._last_sent is None or now - self._last_sent_t < self.keepalive_s:
            return False
        return self.measured_q is None or not reached(self.robot, self.measured_q, self._last_sent)

    def _on_target(self, why: str) -> None:
        from .core import parse_number

        if why.startswith("error:"):
            self.message(why[6:], "error")
            return
        try:
            p = np.array([parse_number(t, f"target {a}") for t, a in zip(self.cart.texts(), "xyz", strict=True)]) / MM
            p_send, note, reachable = check_target(p, self.workspace_getter())
        except InputError as exc:
            self.message(str(exc), "error")
            return
        if reachable is None:
            self.cart.reach.setText("workspace: model not available (yet) — target not checked")
            self.cart.reach.setStyleSheet(f"color: {COLORS['warn']};")
        elif reachable:
            self.cart.reach.setText("workspace: reachable")
            self.cart.reach.setStyleSheet(f"color: {COLORS['info']};")
        else:
            self.cart.reach.setText("workspace: " + (note or "outside"))
            self.cart.reach.setStyleSheet(f"color: {COLORS['warn']};")
        self.target = p_send
        self.view.set_data(None, None, p_send)
        if note:
            self.message(note, "warn")
        else:
            self.message(f"target ({', '.join(f'{v * MM:.2f}' for v in p_send)}) mm ({why})")
        out = self.target_throttle.submit(p_send, time.monotonic())
        if out is not None:
            self.backend.publish_target(out)

    def _poll_throttles(self) -> None:
        now = time.monotonic()
        q = self.cmd_throttle.poll(now)
        if q is not None:
            self._publish_command(q)
        elif self._keepalive_due(now):
            self.n_keepalive += 1
            self._publish_command(self._last_sent)
        p = self.target_throttle.poll(now)
        if p is not None:
            self.backend.publish_target(p)

    # --- measured data (display only) -----------------------------------------------------------
    def on_joint_state(self, q: np.ndarray) -> None:
        """Measured joints: shown beside the sliders, never fed into the command.

        The one exception is start-up: until the operator has done anything, the sliders are
        initialised (once, without publishing) from the first measured state, so that the first
        move does not make the other joints jump to home.
        """
        self.measured_q = q
        self._measured_dirty = True
        if not self._initialised and not self.state.touched:
            self._initialised = True
            out = self.state.set_configuration(q, "initialised from the measured joint_states", measured=True)
            self.state.touched = False
            if out.accepted:
                self.joints.show_command(self.state.q)
                self.message(out.message or "", "info" if out.level == "info" else "warn")

    def on_tip(self, p: np.ndarray) -> None:
        """Measured tip: drawn; until a target has been sent, the x/y/z entries start from it."""
        if self.tip is None and self.target is None:
            self.cart.set_point_mm(p * MM)
        self.tip = p
        self._measured_dirty = True

    def on_target_msg(self, p: np.ndarray) -> None:
        """A target seen on the `target` topic (ours or another source's): drawn, never re-sent."""
        self.target = p
        self._measured_dirty = True

    def on_backbone(self, pts: np.ndarray) -> None:
        self.backbone = pts
        self._measured_dirty = True

    def on_diagnostics(self, statuses: list[tuple[str, int, str]]) -> None:
        self.diag.update(statuses)
        head = self.diag.headline()
        if head is not None:
            level, text = head
            self.diag_label.setText(text if len(text) < 140 else text[:137] + "…")
            self.diag_label.setToolTip(text)
            self.diag_label.setStyleSheet(f"color: {DIAG_COLORS.get(level, 'black')};"
                                          + (" font-weight: bold;" if level >= 2 else ""))

    def set_arm_available(self, names: list[str]) -> None:
        self.btn_arm.setEnabled(bool(names))
        self.btn_arm.setToolTip(f"calls {', '.join(names)}" if names else "no 'arm' service (std_srvs/SetBool) found")

    def _refresh(self) -> None:
        if self._measured_dirty:
            self._measured_dirty = False
            self.joints.show_measured(self.measured_q)
            self.view.set_data(self.backbone, self.tip, self.target)
        self.view.redraw()
