"""The ROS 2 nodes ``tralign ros2 teach`` and ``tralign ros2 repeat``: thin rclpy glue.

What the nodes do is in plain classes tested without ROS (:class:`tralign.nav.teach.TeachRecorder`,
:class:`tralign.nav.ros2_node.RepeatNodeLogic`); here messages are moved in and out. rclpy is
imported only when a node starts (the ``ros2`` extra: ``pip install "tralign[ros2]"``, or a
sourced ROS 2 install). Parameters: :mod:`tralign.nav.ros2_params` (docs/robot.md lists them).

**teach** subscribes to the camera, odometry and ``cmd_vel`` and writes the map as it goes;
``~/stop`` (``std_srvs/Trigger``), Ctrl-C or SIGTERM finish it, complete on disk.

**repeat** subscribes to the camera (queue depth 1: always the newest frame, drops counted) and
odometry, and publishes per frame: ``cmd_vel`` (``geometry_msgs/Twist``), ``~/shift`` and
``~/confidence`` (``std_msgs/Float32``, NaN for none), ``~/histogram``
(``std_msgs/Float32MultiArray``, 2 x N: row 0 the shifts in px, row 1 the votes or similarity),
``~/status`` (``diagnostic_msgs/DiagnosticArray`` stamped with the image's stamp: place, distance,
shift, command, frames dropped, last "no estimate" reason...) and, with ``debug_image:=true``,
``~/debug_image`` (``sensor_msgs/Image``, bgr8). The same status goes to ``/diagnostics`` once a
second. Services ``~/start``, ``~/pause``, ``~/stop`` (``std_srvs/Trigger``).
"""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

from tralign.errors import ConfigError, TralignError
from tralign.nav.ros2_messages import diagnostics
from tralign.nav.ros2_params import coerce, parameters_for


def _import_rclpy() -> Any:
    try:
        import rclpy
    except ImportError as err:
        raise ConfigError(
            f"the ROS 2 nodes need rclpy ({err}): pip install 'tralign[ros2]', or source a ROS 2 installation"
        ) from None
    return rclpy


def read_parameters(node: Any, which: str) -> dict[str, Any]:
    """Declare the node's parameters and read them (``-p name:=value`` overrides, typed)."""
    from rcl_interfaces.msg import ParameterDescriptor

    table = parameters_for(which)
    values = {}
    for p in table:
        node.declare_parameter(p.name, p.default, ParameterDescriptor(description=p.doc, dynamic_typing=True))
        values[p.name] = coerce(p, node.get_parameter(p.name).value)
    unknown = sorted(set(getattr(node, "_parameter_overrides", {})) - {p.name for p in table} - {"use_sim_time"})
    if unknown:
        node.get_logger().warning(f"unknown parameters ignored: {', '.join(unknown)} (see `tralign ros2 {which} --help`)")
    if not values["map"]:
        raise ConfigError(f"parameter map is required: tralign ros2 {which} --ros-args -p map:=/path/to/map")
    return values


def _qos(reliable: bool, depth: int) -> Any:
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

    reliability = ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT
    return QoSProfile(depth=depth, history=HistoryPolicy.KEEP_LAST, reliability=reliability)


def _image_type(compressed: bool) -> Any:
    from sensor_msgs.msg import CompressedImage, Image

    return CompressedImage if compressed else Image


def _init(rclpy: Any, argv: list[str] | None) -> threading.Event:
    """rclpy without its own signal handlers: Ctrl-C and SIGTERM set the returned event, so that
    the node can still publish (a zero command, the finished map) before ROS shuts down."""
    import signal

    from rclpy.signals import SignalHandlerOptions

    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    done = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: done.set())
    return done


def _spin(rclpy: Any, node: Any, done: threading.Event) -> None:
    from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor

    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while rclpy.ok() and not done.is_set():
            executor.spin_once(timeout_sec=0.1)
        for _ in range(3):  # let a service's response leave before the node goes
            executor.spin_once(timeout_sec=0.02)
    except ExternalShutdownException:
        pass
    finally:
        executor.remove_node(node)
        executor.shutdown()


#: after a callback's first error (logged at once), how often the count of its further errors is logged (s):
#: each non-finite odometry message logged its own error, at odometry rate
ERROR_SUMMARY_EVERY_S = 10.0


class GuardedCallback:
    """A subscription callback that logs what goes wrong instead of ending the node. The first error is
    logged at once; later ones are counted and logged as one line (how many, the latest) once
    ``every_s`` has passed since the last line, at the next error or :meth:`flush` (the node's 1 Hz
    timer), and whatever is still counted at the end (``flush(final=True)``)."""

    def __init__(self, log: Any, fn: Any, every_s: float = ERROR_SUMMARY_EVERY_S, clock: Any = time.monotonic):
        self.log, self.fn, self.every_s, self.clock = log, fn, every_s, clock
        self.name = getattr(fn, "__name__", "callback")
        self.errors = 0  # all of them, logged or counted
        self._held = 0  # counted since the last line
        self._latest = ""
        self._last_line: float | None = None
        self._lock = threading.Lock()  # callbacks and the timer may run on different executor threads

    def __call__(self, msg: Any) -> None:
        try:
            self.fn(msg)
        except Exception as err:
            self._error(f"{type(err).__name__}: {err}")

    def _error(self, text: str) -> None:
        with self._lock:
            self.errors += 1
            if self._last_line is None:
                self.log.error(f"{self.name}: {text}")
                self._last_line = self.clock()
                return
            self._held += 1
            self._latest = text
        self.flush()

    def flush(self, final: bool = False) -> None:
        """Log the errors counted since the last line, if ``every_s`` has passed (or ``final``)."""
        with self._lock:
            now = self.clock()
            if not self._held or self._last_line is None or (now - self._last_line < self.every_s and not final):
                return
            many = "1 more error" if self._held == 1 else f"{self._held} more errors"
            self.log.error(f"{self.name}: {many} in the last {now - self._last_line:.0f} s, the latest: {self._latest}")
            self._held, self._last_line = 0, now


def _guarded(log: Any, fn: Any) -> GuardedCallback:
    return GuardedCallback(log, fn)


def _trigger(fn: Any) -> Any:
    def callback(request: Any, response: Any) -> Any:
        response.success, response.message = fn()
        return response

    return callback


# --- odometry that does not come (teach and repeat) ------------------------------------------

#: while no odometry arrives, the warning is repeated in the log this often (s)
ODOM_WARNING_EVERY_S = 30.0


def odometry_topics(node: Any) -> list[str] | None:
    """The ``nav_msgs/Odometry`` topics someone publishes, as the node's discovery knows them now
    (not those only subscribed to: the node's own wrong topic was listed); None if it cannot say."""
    try:
        names = (name for name, types in node.get_topic_names_and_types() if "nav_msgs/msg/Odometry" in types)
        return sorted(name for name in names if node.count_publishers(name) > 0)
    except Exception:  # a warning's detail: never the reason the warning is not given
        return None


class OdometryWatch:
    """A wrong ``odom_topic`` was silent: teach's frames waited for odometry that never came, then
    were skipped; repeat's distance stayed 0 m. :meth:`check` (once a second) gives the warning once
    ``timeout_s`` has passed without usable odometry (0: never), for the node's /diagnostics status,
    and logs it every :data:`ODOM_WARNING_EVERY_S`; :meth:`at_end` gives it once more at the end.
    ``missing(topic, waited_s, odometry_topics)`` words it (the node's own ``missing_odometry``)."""

    def __init__(self, node: Any, topic: str, timeout_s: float, missing: Any, clock: Any = time.monotonic):
        self.node, self.topic, self.timeout_s, self.missing, self.clock = node, topic, timeout_s, missing, clock
        self.started = clock()
        self._next_log = self.started + timeout_s

    def check(self) -> str | None:
        now = self.clock()
        if self.timeout_s <= 0 or now - self.started < self.timeout_s:
            return None
        say = now >= self._next_log  # the topics are looked up only for the log's line
        message: str | None = self.missing(self.topic, now - self.started, odometry_topics(self.node) if say else None)
        if message is not None and say:
            self.node.get_logger().warning(message)
            self._next_log = now + ODOM_WARNING_EVERY_S
        return message

    def at_end(self) -> str | None:
        message: str | None = self.missing(self.topic, self.clock() - self.started, odometry_topics(self.node))
        return message


# --- teach ------------------------------------------------------------------------------------


def teach_main(argv: list[str] | None = None) -> int:
    """``tralign ros2 teach --ros-args -p map:=DIR ...``: record a map until stopped."""
    rclpy = _import_rclpy()
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Twist
    from nav_msgs.msg import Odometry
    from rclpy.node import Node
    from std_srvs.srv import Trigger

    from tralign.nav.teach import TeachRecorder, summary_lines

    done = _init(rclpy, argv)
    node = Node("tralign_teach")
    log = node.get_logger()
    try:
        p = read_parameters(node, "teach")
        topic = node.resolve_topic_name(p["image_topic"])
        recorder = TeachRecorder(
            p["map"],
            p["traversal"] or "teach",
            p["spacing"],
            topic=topic,
            condition=p["condition"],
            overwrite=p["overwrite"],
            velocity_source=p["velocity_source"],
            image_bits=p["image_bits"],
        )
    except TralignError as err:
        log.error(str(err))
        node.destroy_node()
        rclpy.try_shutdown()
        return 2
    compressed = p["compressed"]

    def on_image(msg: Any) -> None:
        recorder.on_image(msg, compressed)

    guarded = [_guarded(log, on_image), _guarded(log, recorder.on_odometry), _guarded(log, recorder.on_cmd_vel)]
    node.create_subscription(_image_type(compressed), p["image_topic"], guarded[0], _qos(p["reliable"], 10))
    node.create_subscription(Odometry, p["odom_topic"], guarded[1], _qos(p["reliable"], 100))
    node.create_subscription(Twist, p["cmd_vel_topic"], guarded[2], _qos(p["reliable"], 100))

    def stop() -> tuple[bool, str]:
        summary = recorder.finish()
        done.set()
        return True, f"map complete: {summary['frames_kept']} frames, {summary['distance_m']:.2f} m -> {summary['csv']}"

    node.create_service(Trigger, "~/stop", _trigger(stop))
    diag = node.create_publisher(DiagnosticArray, "/diagnostics", 10)
    odom_topic = node.resolve_topic_name(p["odom_topic"])
    watch = OdometryWatch(node, odom_topic, p["odom_timeout"], recorder.missing_odometry)

    def every_second() -> None:
        for callback in guarded:
            callback.flush()
        missing = watch.check()
        level, message = ("warn", missing) if missing is not None else ("ok", "recording")
        diag.publish(
            diagnostics(
                "tralign teach", {k: v for k, v in recorder.summary().items() if k != "problems"}, time.time_ns(), level, message
            )
        )

    node.create_timer(1.0, every_second)
    log.info(f"teaching {p['map']} (traversal {recorder.traversal}) from {topic} and {odom_topic}; stop: ~/stop or Ctrl-C")
    try:
        _spin(rclpy, node, done)
    finally:
        for callback in guarded:
            callback.flush(final=True)
        for line in summary_lines(recorder.finish()):
            print(line, flush=True)
        missing = watch.at_end()
        if missing is not None:
            print(f"tralign teach: warning: {missing}", flush=True)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


# --- repeat -----------------------------------------------------------------------------------


def load_profile(p: dict[str, Any]) -> tuple[Any, str]:
    """The taught profile the parameters name, or the map's own, or a constant speed; and where from."""
    from tralign.datasets import bearnav
    from tralign.nav.controller import TaughtProfile
    from tralign.nav.teach import profile_path

    folder = Path(p["map"])
    if p["profile"]:
        path = Path(p["profile"])
    elif (folder / "consolidated.csv").is_file():
        path = profile_path(folder, p["traversal"] or None)
    elif bearnav.detect(folder):
        path = folder / f"{p['traversal'] or sorted(bearnav._map_files(folder))[0]}.yaml"
    else:
        path = None
    if path is not None and path.is_file():
        return TaughtProfile.from_bearnav(path), str(path)
    if p["profile"]:
        raise ConfigError(f"profile {path} not found")
    return TaughtProfile.constant(p["forward"]), f"constant {p['forward']} m/s (no profile in the map)"


def build_logic(p: dict[str, Any], publish: Any) -> Any:
    """The repeat logic the parameters describe (method loaded, first places prepared)."""
    import tralign
    from tralign.api import threaded_parts
    from tralign.evaluation import executors
    from tralign.nav.controller import ControllerConfig, RepeatController
    from tralign.nav.ros2_node import RepeatNodeLogic

    threads = p["threads"]
    if threads > 0:  # before the method loads: what reads OMP_NUM_THREADS once reads it now
        executors.pin_threads(threads)
    # -p threads:=N never reached load_method: fuse's stages (also as multi's inner method) ran one
    # after another on a robot
    aligner = tralign.load_method(p["method"], threads=threads or None)
    if threads > 1 and threaded_parts(aligner.method):
        # its N threads run with one OpenCV/torch thread each, as docs/robot.md measured fuse@2: with two
        # library threads each, fuse@2 took more CPU a frame in every probe (e.g. 97 vs 51 ms, 2 shared cores)
        executors.pin_threads(1)
    map_ = tralign.Map.from_folder(p["map"], traversal=p["traversal"] or None)
    profile, _ = load_profile(p)
    config = ControllerConfig(
        pixel_turn_gain=p["pixel_turn_gain"],
        max_correction=p["max_correction"] or None,
        min_confidence=p["min_confidence"] or None,
    )
    controller = RepeatController(aligner, map_, profile, config)
    first = controller.prepared_place(0)  # warm-up: lazy model loading happens now, not on the first frame
    controller.aligner.use_map(first)
    controller.aligner.align(map_.places[0].load(color=getattr(controller.aligner.method, "color", False)))
    finish = None if p["finish_margin"] < 0 else p["finish_margin"]
    logic = RepeatNodeLogic(
        controller,
        publish,
        autostart=p["autostart"],
        finish_margin_m=finish,
        odom_wait_s=p["odom_wait"],
        image_bits=p["image_bits"],
    )
    if p.get("record_experience"):
        from tralign.nav.experiences import ExperienceRecorder

        recorder = ExperienceRecorder(map_, label=p.get("experience_label") or None, method=p["method"])
        logic.frame_hooks.append(recorder.on_frame)
        logic.finished_hooks.append(recorder.on_finished)
        logic.recorder = recorder  # type: ignore[attr-defined]
    return logic


def repeat_main(argv: list[str] | None = None) -> int:
    """``tralign ros2 repeat --ros-args -p map:=DIR -p method:=SPEC ...``: follow a taught map."""
    rclpy = _import_rclpy()
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import Twist
    from nav_msgs.msg import Odometry
    from rclpy.node import Node
    from std_srvs.srv import Trigger

    from tralign.nav.ros2_outputs import FramePublisher
    from tralign.nav.teach import image_bits_warning

    done = _init(rclpy, argv)
    node = Node("tralign_repeat")
    log = node.get_logger()
    cmd_pub: Any = None

    def publish(forward: float, angular: float) -> None:
        twist = Twist()
        twist.linear.x, twist.angular.z = float(forward), float(angular)
        cmd_pub.publish(twist)

    try:
        p = read_parameters(node, "repeat")
        logic = build_logic(p, publish)
    except TralignError as err:
        log.error(str(err))
        node.destroy_node()
        rclpy.try_shutdown()
        return 2
    if warning := image_bits_warning(p["map"], p["traversal"] or None, p["image_bits"]):
        log.warning(warning)
    cmd_pub = node.create_publisher(Twist, p["cmd_vel_topic"], 10)
    outputs = FramePublisher(node, logic, debug=p["debug_image"])
    logic.frame_hooks.append(outputs.on_frame)
    logic.finished_hooks.append(lambda report: log.info(f"repeat {logic.state}: {report.reason}, {len(report.frames)} frames"))
    recorder = getattr(logic, "recorder", None)
    if recorder is not None:  # its hook ran first
        logic.finished_hooks.append(
            lambda _: log.info(f"experience {recorder.label}: {recorder.added} places, {recorder.saved_to}")
        )
    compressed = p["compressed"]
    if not compressed and not p["reliable"]:
        # measured (benchmarks/ros2_latency.py): best-effort Fast DDS over UDP lost 60-73 % of 1.1 MB frames
        log.info(
            "best-effort raw images: DDS may lose large frames in transport (frames_received in ~/status counts "
            "what arrived); -p reliable:=true when the camera publishes reliably, or compressed:=true"
        )
    # DDS keeps a few frames so that the callback sees each one (and counts those it replaces);
    # the logic keeps only the newest: queue depth 1 where it matters, in front of the aligner
    node.create_subscription(
        _image_type(compressed), p["image_topic"], lambda m: logic.submit(m, compressed), _qos(p["reliable"], 5)
    )
    on_odometry = _guarded(log, logic.on_odometry)  # a non-finite message raises: at odometry rate
    node.create_subscription(Odometry, p["odom_topic"], on_odometry, _qos(p["reliable"], 100))
    for name in ("start", "pause", "stop"):
        node.create_service(Trigger, f"~/{name}", _trigger(getattr(logic, name)))
    diag = node.create_publisher(DiagnosticArray, "/diagnostics", 10)
    odom_topic = node.resolve_topic_name(p["odom_topic"])
    watch = OdometryWatch(node, odom_topic, p["odom_timeout"], logic.missing_odometry)

    def every_second() -> None:
        on_odometry.flush()
        if p["image_timeout"] > 0 and logic.watchdog(p["image_timeout"]):
            log.warning(logic.last_no_estimate_reason)
        level, message = outputs.level()
        missing = watch.check()
        if missing is not None:  # a bad frame's error stays an error, with the warning after it
            level, message = ("error", f"{message}; {missing}") if level == "error" else ("warn", missing)
        diag.publish(diagnostics("tralign repeat", logic.status(), time.time_ns(), level, message))

    node.create_timer(1.0, every_second)
    stop_worker = threading.Event()

    def work() -> None:
        while not stop_worker.is_set():
            try:
                logic.process_next(timeout=0.1)
            except Exception as err:  # the worker must survive anything a frame does
                log.error(f"frame failed: {type(err).__name__}: {err}")

    worker = threading.Thread(target=work, name="tralign-align", daemon=True)
    worker.start()
    _, profile_source = load_profile(p)
    log.info(
        f"repeating {p['map']} ({len(logic.controller.map)} places, profile {profile_source}) with {p['method']} "
        f"by the odometry on {odom_topic}; "
        f"state {logic.state}; services ~/start ~/pause ~/stop"
    )
    try:
        _spin(rclpy, node, done)
    finally:
        stop_worker.set()
        worker.join(timeout=5)
        on_odometry.flush(final=True)
        try:
            logic.stop()  # the robot is left with a zero command (a no-op if the repeat already ended)
        except Exception as err:  # a finished hook (saving the experience) failed: the node still shuts down
            log.error(f"at stop: {type(err).__name__}: {err}")
        status = logic.status()
        print(
            f"tralign repeat: {status['frames_processed']} frames processed, {status['frames_dropped']} dropped, "
            f"{status['frames_bad']} bad, {status['frames_no_estimate']} without estimate",
            flush=True,
        )
        missing = watch.at_end()
        if missing is not None:
            print(f"tralign repeat: warning: {missing}", flush=True)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0
