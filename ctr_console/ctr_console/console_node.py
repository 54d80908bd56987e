"""Console node (issue 21): the operator's web console, ``ctr-run ctr_console console_node``, on
http://127.0.0.1:8090/ by default.  A thin adapter: the page and its server are ctr_console.server, what it shows is
ctr_console.state, the live view ctr_console.overlay, the vessel line ctr_console.geometry, the access rule
ctr_console.access, the jog ctr_console.jog.

The console sends only what the teleop path sends, so the controller's supervisor judges every request:
  joy (sensor_msgs/Joy, DEFAULT_QOS): the page's deadman-gated jog, laid out for the teleop node's map
    (teleop_config), at joy_rate_hz while the deadman is held, and one release message when it is let go;
  estop (std_msgs/Bool, LATCHED_QOS): true from the E-STOP button, false from the release button;
  controller/set_mode (ctr_msgs/srv/SetMode) with the operator's vessel direction x_T (frame O; zero until the
    operator has dragged one: ADVANCE is then refused by the console with the reason), controller/auto_orient
    (std_srvs/Trigger).
Subscribes  microscope/image_raw (IMAGE_QOS, mono8 or bgr8), guidewire/observation, force/estimate, joints_topic
  (DEFAULT_QOS / SERVO_QOS), controller/state (LATCHED_QOS).  A malformed message is dropped and counted
  (diagnostics, and the page's "dropped" line).
Security  bound to loopback (parameter host) it needs no token; bound elsewhere it requires the token (parameter
  token, or one generated and printed at start) for every control action and the stream, and it refuses
  cross-origin requests everywhere (ctr_console.access).
Cost  a frame is JPEG-encoded (grey, as it came) only while a page is connected, at most frame_rate_hz (<= 10 Hz);
  the page draws the overlay (ctr_console.overlay) itself.  Every input is polled (when a page asks, else at 2 Hz),
  none has a callback.
"""
from __future__ import annotations

import concurrent.futures
import sys
import threading
import time

import numpy as np
from ctr_msgs.msg import ControllerState, GuideWireObservation, TipForce
from ctr_msgs.srv import SetMode
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Image, JointState, Joy
from std_msgs.msg import Bool
from std_srvs.srv import Trigger

from ctr_common.contract import Mode, mode_name
from ctr_common.node_util import (DEFAULT_QOS, IMAGE_QOS, LATCHED_QOS, SERVO_QOS, Diagnostics, PolledSubscription,
                                  declare, run)
from ctr_console import overlay
from ctr_console.access import is_loopback, new_token
from ctr_console.jog import JogState, joy_layout
from ctr_console.server import ConsoleServer, make_app
from ctr_console.state import ConsoleState
from ctr_control.teleop import TeleopParams
from ctr_vision.segment import Calibration

MAX_FRAME_RATE_HZ = 10.0
ABSORB_RATE_HZ = 2.0      # inputs drained at least this often [Hz] (controller/state's queue holds 1 s)


def _done(ok: bool, text: str) -> concurrent.futures.Future:
    f = concurrent.futures.Future()
    f.set_result((ok, text))
    return f


class ConsoleNode(Node):
    """console: the web console's ROS side (module docstring)."""

    def __init__(self, **kwargs):
        super().__init__("console", **kwargs)
        host = declare(self, "host", "127.0.0.1", "address the web server binds to; anything but loopback "
                       "requires the token [IP address]")
        port = declare(self, "port", 8090, "TCP port of the web server (0 = any free one) [-]")
        token = declare(self, "token", "", "access token required when bound outside loopback; '' = generate "
                        "one and print it (a generated one is not a parameter, so no parameter service shows it) "
                        "[text]")
        state_rate = declare(self, "state_rate_hz", 10.0, "state updates sent to each page [Hz]")
        frame_rate = declare(self, "frame_rate_hz", 10.0, f"live-view frames sent to each page, at most "
                             f"{MAX_FRAME_RATE_HZ:.0f} [Hz]")
        self.jpeg_quality = declare(self, "jpeg_quality", 80, "JPEG quality of the live view [1-100]")
        joy_rate = declare(self, "joy_rate_hz", 50.0, "joy publishing rate while the deadman is held [Hz]")
        jog_timeout = declare(self, "jog_timeout_s", 0.25, "page silent this long while jogging -> deadman "
                              "released [s]")
        config = declare(self, "teleop_config", "", "the teleop node's map (share/ctr_control/config/teleop_*.yaml) "
                         "the joy messages are laid out for; '' = its default map (teleop.yaml) [path]")
        joints_topic = declare(self, "joints_topic", "measured_js", "joint states for the stage position and the "
                               "stent pusher [topic]")
        pixel = declare(self, "pixel_size_m", 20e-6, "microscope pixel size in the object plane (the vision "
                        "node's calibration) [m/px]")
        ou = declare(self, "origin_u_px", 80.0, "image column of the world origin W [px]")
        ov = declare(self, "origin_v_px", 380.0, "image row of the world origin W [px]")
        rot = declare(self, "rotation_rad", 0.0, "angle of x_O in the picture, counter-clockwise as seen [rad]")
        limit = declare(self, "force_limit_n", 0.015, "the controller's tip-force limit in ORIENT/ADVANCE [N]")
        idle_limit = declare(self, "idle_force_limit_n", 0.05, "the controller's tip-force limit in IDLE [N]")
        if not 0 < frame_rate <= MAX_FRAME_RATE_HZ:
            raise ValueError(f"frame_rate_hz must be in (0, {MAX_FRAME_RATE_HZ:.0f}] [Hz]")
        if not (joy_rate > 0 and jog_timeout > 0 and 1 <= self.jpeg_quality <= 100):
            raise ValueError("joy_rate_hz and jog_timeout_s must be > 0, jpeg_quality in [1, 100]")
        self.world = Calibration(pixel, (ou, ov), rot)
        self.teleop = TeleopParams.from_yaml(config) if config else TeleopParams()
        self.state = ConsoleState(force_limit=limit, idle_force_limit=idle_limit)
        self.jog_state = JogState(timeout=jog_timeout)
        self._lock = threading.Lock()
        self._image, self._image_seq, self._frame = None, 0, None   # newest image, its number, (seq, jpeg)
        self._was_active = False
        self.diag = Diagnostics(self)
        self._pub_joy = self.create_publisher(Joy, "joy", DEFAULT_QOS)
        self._pub_estop = self.create_publisher(Bool, "estop", LATCHED_QOS)
        self._set_mode = self.create_client(SetMode, "controller/set_mode")
        self._auto = self.create_client(Trigger, "controller/auto_orient")
        # Every input is a polled subscription, drained by a 2 Hz timer and whenever a page asks (_absorb): no
        # executor callback per message (controller/state and the joints arrive at 50 Hz or more; a callback each
        # cost more than the rest of the console together).  controller/state keeps a queue deep enough for every
        # message between two drains, so the event log misses no hold; the others keep their newest.
        state_qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50, reliability=ReliabilityPolicy.RELIABLE,
                               durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self._inputs = [
            (PolledSubscription(self, Image, "microscope/image_raw", IMAGE_QOS), self._on_image),
            (PolledSubscription(self, GuideWireObservation, "guidewire/observation", DEFAULT_QOS), self._on_obs),
            (PolledSubscription(self, TipForce, "force/estimate", DEFAULT_QOS), self._on_force),
            (PolledSubscription(self, ControllerState, "controller/state", state_qos), self._on_state),
            (PolledSubscription(self, JointState, joints_topic, SERVO_QOS if joints_topic == "measured_js"
                                else DEFAULT_QOS), self._on_joints),
        ]
        self.create_timer(1.0 / ABSORB_RATE_HZ, self._absorb)
        self._joy_timer = self.create_timer(1.0 / joy_rate, self._publish_joy)
        self._joy_timer.cancel()          # runs only while the deadman is held (jog)
        if not is_loopback(host) and not token:
            token = new_token()
            print(f"[console] bound to {host}: token {token}", flush=True)
        self.token = token
        app = make_app(self, host, token if not is_loopback(host) else "", state_rate, frame_rate)
        self.server = ConsoleServer(app, host, port)
        self.server.start()
        url = f"http://{host}:{self.server.port}/"
        # the token goes to this process's output only, never into the log (rosout is on the ROS graph)
        self.get_logger().info(f"console on {url}" + ("" if is_loopback(host) else " (token required)"))
        print(f"[console] open {url}" + ("" if is_loopback(host) else f"?token={token}"), flush=True)

    def close(self):
        """Release the deadman, stop the web server, close the polled subscriptions."""
        self.jog({"type": "jog", "deadman": False})
        self.server.stop()
        for sub, _ in self._inputs:
            sub.close()

    # --- inputs (called by _absorb with the lock held; t: arrival, monotonic [s]) ----------------------------
    def _absorb(self):
        """Take every input message received since the last call and hand it to the aggregate."""
        mono_minus_wall = time.monotonic() - time.time()
        with self._lock:
            for sub, handle in self._inputs:
                for msg, received_ns in sub.take_all(stamped=True):
                    try:
                        handle(received_ns * 1e-9 + mono_minus_wall, msg)
                    except (ValueError, TypeError, IndexError) as exc:   # a malformed message, dropped, counted
                        self._drop(f"{sub.topic.split('/')[-1]}_malformed", repr(exc))

    def _drop(self, cause: str, detail: str) -> None:
        self.state.drop(cause)
        self.diag.drop("console", cause, detail)

    def _on_image(self, t, msg):
        channels = {"mono8": 1, "bgr8": 3}.get(msg.encoding)
        n = msg.height * msg.step
        if channels is None or msg.width * channels > msg.step or len(msg.data) < n or msg.height == 0:
            self._drop("image_malformed", f"{msg.encoding} {msg.width}x{msg.height} step {msg.step}")
            return
        img = np.frombuffer(msg.data, np.uint8, n).reshape(msg.height, msg.step)[:, :msg.width * channels]
        self._image = img if channels == 1 else img.reshape(msg.height, msg.width, 3)
        self._image_seq += 1
        self.state.on_image(t)

    def _on_obs(self, t, m):
        if len(m.centerline_x) != len(m.centerline_y):
            self._drop("observation_malformed", f"centreline of {len(m.centerline_x)} x, {len(m.centerline_y)} y")
            return
        self.state.on_observation(t, m.valid, (m.exit.x, m.exit.y), (m.tip.x, m.tip.y),
                                  np.column_stack([m.centerline_x, m.centerline_y]), m.tip_angle,
                                  m.hole_valid, m.inserted_length)

    def _on_force(self, t, m):
        self.state.on_force(t, m.valid, (m.force.x, m.force.y), list(m.covariance), m.reason)

    def _on_state(self, t, m):
        self.state.on_controller(t, m.mode, m.fault, (m.tip_reference.x, m.tip_reference.y, m.tip_reference.z),
                                 (m.tip_estimate.x, m.tip_estimate.y, m.tip_estimate.z), m.loop_rate,
                                 m.loop_period_p99)

    def _on_joints(self, t, m):
        if len(m.name) != len(m.position):
            self._drop("joints_malformed", f"{len(m.name)} names, {len(m.position)} positions")
            return
        self.state.on_joints(t, dict(zip(m.name, m.position)))

    # --- the backend of ctr_console.server (called from the web server's thread) ---------------------------
    def dropped(self, cause: str, detail: str = "") -> None:
        with self._lock:
            self._drop(cause, detail)

    def snapshot(self) -> dict:
        """The page's state, with the overlay in picture pixels."""
        self._absorb()
        with self._lock:
            snap = self.state.snapshot(time.monotonic())
            if self._pub_joy.get_subscription_count() == 0:
                snap["stale"].append("joy: no teleop node subscribes; jogging moves nothing")
            s = self.state
            snap["overlay"] = overlay.overlay_pixels(self.world, s.stage_xy(), s.observation, s.vessel_direction,
                                                     s.controller.get("tip_reference"))
        return snap

    def frame(self):
        """(sequence, JPEG) of the newest image (taken by the state update just before), encoded once per image."""
        with self._lock:
            img, seq = self._image, self._image_seq
            if img is None:
                return None
            if self._frame is not None and self._frame[0] == seq:
                return self._frame
        data = overlay.jpeg(img, self.jpeg_quality)
        with self._lock:
            self._frame = (seq, data)
        return self._frame

    def set_mode(self, name: str, direction=None) -> concurrent.futures.Future:
        mode = Mode[name]
        with self._lock:
            d = direction if direction is not None else self.state.vessel_direction
        if mode == Mode.ADVANCE and d is None:
            return self._note(False, "refused by the console: ADVANCE needs the vessel direction; drag a line "
                              "along the vessel on the live view", f"set_mode {name}")
        req = SetMode.Request(mode=int(mode))
        if d is not None:
            req.vessel_direction.x, req.vessel_direction.y, req.vessel_direction.z = (float(v) for v in d)
        return self._call(self._set_mode, req, f"set_mode {name}", lambda r: (r.accepted, r.message))

    def auto_orient(self) -> concurrent.futures.Future:
        return self._call(self._auto, Trigger.Request(), "auto_orient", lambda r: (r.success, r.message))

    def set_vessel(self, start, end) -> concurrent.futures.Future:
        """x_T from the dragged line; sent now with the controller's current mode (IDLE / ORIENT / ADVANCE: the
        mode is requested again, which in ORIENT takes the tip reference afresh), kept for the next request in
        FAULT."""
        d = self.world.direction_of_line(start, end)
        with self._lock:
            self.state.vessel_direction = [float(v) for v in d]
            mode = self.state.controller.get("mode")
        text = f"x_T = ({d[0]:.4f}, {d[1]:.4f}, 0) in frame O"
        if mode not in (Mode.IDLE, Mode.ORIENT, Mode.ADVANCE):
            return self._note(True, f"{text}: kept for the next mode request (controller in "
                              f"{mode_name(mode) if mode is not None else 'no state'})", "vessel")
        return self.set_mode(Mode(mode).name, d)

    def estop(self, value: bool) -> None:
        self._pub_estop.publish(Bool(data=bool(value)))
        with self._lock:
            self.state.note(time.monotonic(), "estop", f"estop {str(value).lower()} published by the console")
        log = self.get_logger()
        (log.error if value else log.warning)(f"console: estop {str(value).lower()} published")

    def jog(self, msg: dict) -> None:
        """A jog message from the page (ValueError for a bad one, nothing applied); a release is published now."""
        with self._lock:
            self.jog_state.update(time.monotonic(), msg)
            released = not self.jog_state.deadman
        if released:
            self._publish_joy()
        elif self._joy_timer.is_canceled():
            self._joy_timer.reset()
            self._publish_joy()

    # --- outputs -------------------------------------------------------------------------------------------
    def _publish_joy(self):
        with self._lock:
            active = self.jog_state.active(time.monotonic())
            if not active:
                self._joy_timer.cancel()
            if not active and not self._was_active:
                return
            self._was_active = active
            axes, buttons = joy_layout(self.teleop, active, self.jog_state.deflection if active else {})
        msg = Joy(axes=axes, buttons=buttons)
        msg.header.stamp = self.get_clock().now().to_msg()
        self._pub_joy.publish(msg)

    def _note(self, ok: bool, text: str, what: str) -> concurrent.futures.Future:
        with self._lock:
            self.state.note(time.monotonic(), "accepted" if ok else "refusal", f"{what}: {text}")
        return _done(ok, text)

    def _call(self, client, request, what, unpack) -> concurrent.futures.Future:
        out = concurrent.futures.Future()
        if not client.service_is_ready():
            return self._note(False, f"service '{client.srv_name}' not available", what)

        def done(f):
            try:
                ok, text = unpack(f.result())
            except Exception as exc:  # noqa: BLE001 - a failed call is reported, never raised into the executor
                ok, text = False, f"call failed: {exc!r}"
            self._note(ok, text, what)
            out.set_result((ok, text))

        client.call_async(request).add_done_callback(done)
        return out


def main(args=None):
    try:
        return run(ConsoleNode, args=args)
    except OSError as exc:   # the port taken, the address not ours
        print(f"[console] error: cannot serve: {exc}", file=sys.stderr, flush=True)
        return 1


if __name__ == "__main__":
    sys.exit(main())
