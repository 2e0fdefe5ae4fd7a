"""The ROS 2 nodes under real rclpy, over DDS, in a private network namespace with only loopback.

A teach bag (images + odometry, written here with rosbags) is played to ``tralign ros2 teach``:
the map it writes must equal ``tralign import-bag``'s on the same bag. A repeat bag (JPEG
frames shifted by known amounts) is played to ``tralign ros2 repeat`` in lock-step (each frame
after the previous one's status, so that none is dropped however slow the machine): the commands
it publishes must equal ``tralign replay``'s (with the map's taught profile) on the same bags.

Timing tolerance: the repeat node steers with the odometry that has arrived when a frame is
aligned, which may be one or two odometry messages (0.1-0.2 m at 1 m/s) older than the frame's
own stamp (replay interpolates at the stamp). The bags are built so that a lag below 0.25 m
changes neither the nearest map place (places every 0.5 m, frames at the places) nor the taught
command (it changes midway between places); the test checks that the node's distance is within
that lag, and then that its commands equal replay's exactly.

Skipped, with the reason, where rclpy is not installed (the ``ros2`` extra) or network
namespaces are not permitted. Bounded: the scenario has timeouts everywhere and the whole
process group is killed if it overruns.
"""

from __future__ import annotations

import csv
import importlib.util
import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from conftest import REPO

pytest.importorskip("rosbags", reason="rosbags not installed (pip install 'tralign[bags]')")

from bag_helpers import REPEAT_SHIFTS, TEACH_FRAMES, taught_angular, write_drive_bag

NETNS = REPO / "scripts" / "netns-run"


def netns_problem() -> str | None:
    """Why the DDS test cannot run here, or None."""
    if importlib.util.find_spec("rclpy") is None:
        return "rclpy not installed (the ros2 extra: pip install 'tralign[ros2]')"
    for tool in ("unshare", "ip"):
        if shutil.which(tool) is None:
            return f"{tool} not found: cannot make a private network namespace"
    probe = subprocess.run([str(NETNS), "true"], capture_output=True, text=True, timeout=20)
    if probe.returncode != 0:
        return f"network namespaces not permitted here: {probe.stderr.strip()[:200]}"
    return None


def run_scenario(tmp_path: Path, teach_bag: Path, repeat_bag: Path | None, *extra: str) -> dict:
    env = {
        **os.environ,
        "ROS_LOG_DIR": str(tmp_path / "ros-log"),
        "ROS_HOME": str(tmp_path / "ros-home"),
        "PYTHONUNBUFFERED": "1",
    }
    env.pop("ROS_DOMAIN_ID", None)
    out = tmp_path / "scenario.json"
    cmd = [str(NETNS), sys.executable, str(REPO / "tests" / "ros2_scenario.py")]
    cmd += ["--map", str(tmp_path / "map"), "--teach-bag", str(teach_bag), "--out", str(out), *extra]
    cmd += [] if repeat_bag is None else ["--repeat-bag", str(repeat_bag)]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        output, _ = proc.communicate(timeout=150)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)  # the scenario and every node it started
        output, _ = proc.communicate()
        pytest.fail(f"the DDS scenario ran past 150 s:\n{output[-3000:]}")
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    logs = "".join(f"\n--- {p.name}\n{p.read_text()[-2000:]}" for p in sorted(tmp_path.glob("*-node.log")))
    assert proc.returncode == 0 and out.is_file(), f"scenario failed ({proc.returncode}):\n{output[-3000:]}{logs}"
    return json.loads(out.read_text()) | {"logs": output[-3000:] + logs}


def read_rows(csv_path: Path) -> list[dict[str, str]]:
    with csv_path.open(newline="") as f:
        return [{k: v for k, v in row.items() if k != "bag"} for row in csv.DictReader(f)]


@pytest.mark.slow
def test_teach_then_repeat_over_dds_equal_import_bag_and_replay(tmp_path: Path) -> None:
    problem = netns_problem()
    if problem:
        pytest.skip(problem)
    from tralign.datasets.rosbag import import_bag
    from tralign.nav.controller import ControllerConfig, TaughtProfile
    from tralign.nav.replay import replay

    teach_bag = write_drive_bag(tmp_path / "teach", [0] * TEACH_FRAMES, compressed=False)
    repeat_bag = write_drive_bag(tmp_path / "repeat", REPEAT_SHIFTS, compressed=True)
    result = run_scenario(tmp_path, teach_bag, repeat_bag)
    logs = result["logs"]

    # teach: the same frames, rows and pixels as import-bag --every 0.5m
    teach = result["teach"]
    assert teach["stop"]["success"] and teach["rc"] == 0, logs
    assert teach["published"]["/cam"] == TEACH_FRAMES
    import_bag(teach_bag, "/cam", tmp_path / "imported", every="0.5m", traversal="teach")
    ours, theirs = read_rows(tmp_path / "map" / "consolidated.csv"), read_rows(tmp_path / "imported" / "consolidated.csv")
    assert len(ours) == TEACH_FRAMES and ours == theirs, logs
    for row in ours:
        a = cv2.imread(str(tmp_path / "map" / row["image"]), cv2.IMREAD_UNCHANGED)
        b = cv2.imread(str(tmp_path / "imported" / row["image"]), cv2.IMREAD_UNCHANGED)
        assert a is not None and np.array_equal(a, b), row["image"]
    profile = TaughtProfile.from_bearnav(tmp_path / "map" / "profiles" / "teach.yaml")
    assert profile.at(0.5) == pytest.approx((1.0, taught_angular(0.5))) and profile.at(1.0) == pytest.approx(
        (1.0, taught_angular(1.0))
    )

    # repeat: every frame's command is replay's for that frame
    rep = result["repeat"]
    assert rep["rc"] == 0 and rep["pause"]["success"] and rep["stop"]["success"], logs
    table, _ = replay(
        teach_bag, repeat_bag, "/cam", "star-brief", repeat_topic="/cam/compressed", profile=profile, config=ControllerConfig()
    )
    expected = {int(r.stamp_ns): r for r in table.itertuples()}
    statuses, commands = rep["statuses"], rep["commands"]
    last = statuses[-1]
    # played in lock-step: every frame is aligned (the newest-frame queue and its drops: test_ros2_node.py)
    assert int(last["frames_processed"]) == len(REPEAT_SHIFTS) and int(last["frames_dropped"]) == 0, logs
    assert int(last["frames_bad"]) == 0 and len(commands) == len(statuses) == len(REPEAT_SHIFTS)
    for status, (forward, angular) in zip(statuses, commands, strict=True):
        row = expected[int(status["stamp_ns"])]
        lag = row.distance_m - float(status["distance_m"])
        assert -1e-6 <= lag < 0.25, f"odometry lag {lag:.3f} m is outside the stated tolerance"
        found = row.shift_px == row.shift_px  # NaN: no estimate
        assert status["shift_px"] == "" if not found else float(status["shift_px"]) == pytest.approx(row.shift_px, abs=1e-6)
        assert (forward, angular) == (pytest.approx(row.forward, abs=1e-9), pytest.approx(row.angular, abs=1e-9))
    assert rep["after_pause"] and rep["after_pause"][0] == [0.0, 0.0], "pausing publishes a zero command"
    assert table["shift_px"].astype(float).to_numpy() == pytest.approx(REPEAT_SHIFTS, abs=3)


@pytest.mark.slow
def test_teach_warns_when_no_odometry_arrives_on_its_topic(tmp_path: Path) -> None:
    # a wrong odom_topic was silent: every frame waited for odometry, then was skipped
    problem = netns_problem()
    if problem:
        pytest.skip(problem)
    teach_bag = write_drive_bag(tmp_path / "teach", [0] * TEACH_FRAMES, compressed=False)
    result = run_scenario(tmp_path, teach_bag, None, "--wrong-odometry")
    wrong, logs = result["wrong_odometry"], result["logs"]
    assert wrong["stop"]["success"] and wrong["rc"] == 0, logs
    log = wrong["log"]
    assert "[WARN]" in log and "no odometry received on /odom_wrong in" in log, logs  # while teaching
    # said again at the end, after the bag's frames came: /odom (the bag's) is published, /odom_wrong only subscribed
    end = log.split("tralign teach: warning: ", 1)[-1]
    assert end.startswith("no odometry received on /odom_wrong in") and f"{TEACH_FRAMES} camera frames received" in end, logs
    assert "nav_msgs/Odometry topics now: /odom;" in end and "odom_topic:=" in end, logs


@pytest.mark.slow
def test_repeat_warns_when_no_odometry_arrives_on_its_topic(tmp_path: Path) -> None:
    # a wrong odom_topic was silent: the distance stayed 0 m, every frame was aligned with the first
    # map place and the repeat never finished
    problem = netns_problem()
    if problem:
        pytest.skip(problem)
    from tralign.datasets.rosbag import import_bag

    teach_bag = write_drive_bag(tmp_path / "teach", [0] * TEACH_FRAMES, compressed=False)
    repeat_bag = write_drive_bag(tmp_path / "repeat", REPEAT_SHIFTS, compressed=True)
    import_bag(teach_bag, "/cam", tmp_path / "map", every="0.5m", traversal="teach")
    result = run_scenario(tmp_path, teach_bag, repeat_bag, "--wrong-odometry-repeat")
    wrong, logs = result["wrong_odometry_repeat"], result["logs"]
    assert wrong["rc"] == 0, logs
    log = wrong["log"]
    assert "[WARN]" in log and "no odometry received on /odom_wrong in" in log, logs  # while repeating
    end = log.split("tralign repeat: warning: ", 1)[-1]
    assert end.startswith("no odometry received on /odom_wrong in") and "first map place" in end, logs
    assert "nav_msgs/Odometry topics now: /odom;" in end and "odom_topic:=" in end, logs
    warned = [d for d in wrong["diagnostics"] if d[0] == "tralign repeat" and "no odometry received" in d[2]]
    assert warned and all(level == 1 for _, level, _ in warned), wrong["diagnostics"][-5:]  # WARN


def test_the_odometry_watch_warns_after_its_timeout_and_logs_every_30_s() -> None:
    # shared by teach and repeat: the status warns each second, the log every ODOM_WARNING_EVERY_S
    from tralign.nav.ros2 import ODOM_WARNING_EVERY_S, OdometryWatch

    logged: list[str] = []
    fake = SimpleNamespace(
        get_logger=lambda: SimpleNamespace(warning=logged.append),
        get_topic_names_and_types=lambda: [("/odom", ["nav_msgs/msg/Odometry"]), ("/cam", ["sensor_msgs/msg/Image"])],
        count_publishers=lambda name: 1,
    )
    now = [100.0]
    usable = [False]

    def missing(topic, waited_s, topics):
        return None if usable[0] else f"nothing on {topic} in {waited_s:.0f} s, topics {topics}"

    watch = OdometryWatch(fake, "/odom_wrong", 2.0, missing, clock=lambda: now[0])
    assert watch.check() is None and not logged  # within the timeout
    now[0] += 2.0
    first = "nothing on /odom_wrong in 2 s, topics ['/odom']"  # only the Odometry topic with a publisher
    assert watch.check() == first and logged == [first]
    now[0] += 1.0
    assert watch.check() == "nothing on /odom_wrong in 3 s, topics None" and len(logged) == 1  # status only
    now[0] += ODOM_WARNING_EVERY_S
    assert watch.check() is not None and len(logged) == 2
    assert watch.at_end() == f"nothing on /odom_wrong in {3 + ODOM_WARNING_EVERY_S:.0f} s, topics ['/odom']"
    usable[0] = True
    assert watch.check() is None and watch.at_end() is None
    assert OdometryWatch(fake, "/odom_wrong", 0, missing, clock=lambda: now[0] + 1e6).check() is None  # 0: never


def test_a_callback_s_errors_are_logged_once_then_counted() -> None:
    """The repeat node logged an error for every non-finite odometry message: at 50 Hz, 50 lines a second.
    The first is logged at once, then the count (and the latest) once every ERROR_SUMMARY_EVERY_S."""
    from tralign.nav.ros2 import ERROR_SUMMARY_EVERY_S, GuardedCallback
    from tralign.nav.ros2_node import OdometryTrack

    def odometry(x: float) -> SimpleNamespace:
        return SimpleNamespace(pose=SimpleNamespace(pose=SimpleNamespace(position=SimpleNamespace(x=x, y=0.0, z=0.0))))

    logged: list[str] = []
    now = [100.0]
    track = OdometryTrack()
    on_odometry = GuardedCallback(SimpleNamespace(error=logged.append), track.add, clock=lambda: now[0])
    on_odometry(odometry(float("nan")))
    assert len(logged) == 1 and logged[0].startswith("add: DataError: odometry position (nan, 0.0, 0.0) is not finite")
    for _ in range(49):  # the rest of a second at 50 Hz
        now[0] += 0.02
        on_odometry(odometry(float("nan")))
        on_odometry.flush()  # as the node's 1 Hz timer
    assert len(logged) == 1
    on_odometry(odometry(1.0))  # a good message between them is no error
    now[0] = 100.0 + ERROR_SUMMARY_EVERY_S
    on_odometry(odometry(float("inf")))
    assert len(logged) == 2 and logged[1].startswith(
        f"add: 50 more errors in the last {ERROR_SUMMARY_EVERY_S:.0f} s, the latest: DataError"
    )
    assert "(inf, 0.0, 0.0)" in logged[1] and on_odometry.errors == 51 and track.count == 1 and track.received == 52
    now[0] += 1.0
    on_odometry(odometry(float("nan")))
    on_odometry.flush()
    assert len(logged) == 2  # counted, not yet said
    now[0] += ERROR_SUMMARY_EVERY_S
    on_odometry.flush()  # the timer says it although no further message came
    assert len(logged) == 3 and logged[2].startswith(f"add: 1 more error in the last {ERROR_SUMMARY_EVERY_S + 1:.0f} s")
    now[0] += ERROR_SUMMARY_EVERY_S
    on_odometry(odometry(float("nan")))  # after a quiet interval: at once
    assert len(logged) == 4
    on_odometry(odometry(float("nan")))
    on_odometry.flush(final=True)  # the node's end: nothing counted stays unsaid
    assert len(logged) == 5 and logged[4].startswith("add: 1 more error in the last 0 s")
    on_odometry.flush(final=True)
    assert len(logged) == 5


def repeat_parameters(**values) -> dict:
    from tralign.datasets import sample_path
    from tralign.nav.ros2_params import parameters_for

    return {p.name: p.default for p in parameters_for("repeat")} | {"map": str(sample_path())} | values


def stage_threads(method) -> list[int]:
    """The ``threads`` of a method and of the methods inside it (``multi``'s inner ``fuse``)."""
    found = []
    while method is not None:
        found += [method.threads] if hasattr(method, "threads") else []
        method = getattr(method, "inner", None)
    return found


@pytest.mark.parametrize(
    ("method", "threads", "stages", "pinned"),
    [
        pytest.param("multi:inner=fuse", 2, [2], [2, 1], marks=pytest.mark.slow),  # ~7 s: XFeat's models load
        pytest.param("fuse", 0, [1], [], marks=pytest.mark.slow),
        ("ncc", 3, [], [3]),
        ("ncc", 0, [], []),
    ],
)
def test_the_repeat_node_gives_the_method_its_threads(monkeypatch, method, threads, stages, pinned) -> None:
    # -p threads:=2 pinned OpenCV/torch but never reached load_method: fuse's stages (also as
    # multi's inner method) ran one after another on a robot. They run in the threads, each with one
    # library thread (the configuration docs/robot.md measured as fuse@2); other methods get the
    # library threads. Built as the node builds it, without DDS.
    from tralign.evaluation import executors
    from tralign.nav.ros2 import build_logic

    calls: list[int] = []
    monkeypatch.setattr(executors, "pin_threads", calls.append)  # not this test process's libraries
    logic = build_logic(repeat_parameters(method=method, threads=threads), lambda forward, angular: None)
    assert stage_threads(logic.controller.aligner.method) == stages and calls == pinned


def test_a_stray_argument_is_a_clear_error() -> None:
    from typer.testing import CliRunner

    from tralign.cli.main import app

    result = CliRunner().invoke(app, ["ros2", "teach", "map:=/tmp/x"])
    assert result.exit_code != 0 and "parameters go after --ros-args" in str(result.exception)


def test_without_rclpy_the_package_imports_and_the_nodes_say_what_to_install() -> None:
    code = (
        "import sys\n"
        "sys.modules['rclpy'] = None  # as if the ros2 extra were not installed\n"
        "import tralign.cli.main, tralign.nav.ros2, tralign.nav.ros2_play, tralign.nav.ros2_outputs\n"
        "sys.argv = ['tralign', 'ros2', 'teach', '--ros-args', '-p', 'map:=/tmp/x']\n"
        "tralign.cli.main.main()\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and "pip install 'tralign[ros2]'" in result.stderr, result.stderr


@pytest.mark.parametrize("rate", [0.0, -2.0, float("nan")])
def test_play_refuses_a_bad_rate_before_it_starts_a_node(monkeypatch, tmp_path: Path, rate: float) -> None:
    """Before: --rate 0 was refused only after the node had waited --wait (10) s for
    subscribers, and --rate nan played the whole bag as fast as it could."""
    import tralign.nav.ros2 as ros2
    from tralign.errors import ConfigError
    from tralign.nav.ros2_play import play_main

    def no_rclpy() -> None:
        raise AssertionError("the node was started")

    monkeypatch.setattr(ros2, "_import_rclpy", no_rclpy)
    with pytest.raises(ConfigError, match="rate must be a positive number"):
        play_main(tmp_path, None, rate, False, 10.0, [])


@pytest.mark.parametrize(
    ("name", "message"),
    [("run_0.db3", "data file of a ROS 2 bag: give its folder"), ("run.bag", "ROS 1 bag"), ("map.csv", "not a ROS 2 bag folder")],
)
def test_play_given_a_file_says_what_to_give(monkeypatch, tmp_path: Path, name: str, message: str) -> None:
    """Before: any file, a ROS 2 bag's own .db3 or .mcap too, was 'a ROS 1 bag: convert it with
    rosbags-convert', said after the node had started."""
    import tralign.nav.ros2 as ros2
    from tralign.errors import ConfigError
    from tralign.nav.ros2_play import play_main

    def no_rclpy() -> None:
        raise AssertionError("the node was started")

    monkeypatch.setattr(ros2, "_import_rclpy", no_rclpy)
    (tmp_path / name).write_bytes(b"x")
    with pytest.raises(ConfigError, match=message):
        play_main(tmp_path / name, None, 1.0, False, 10.0, [])
