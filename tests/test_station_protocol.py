"""The operator station over its WebSocket and over topics, without a browser.

A real ``operator_station`` process; the page is played by
:class:`bihap_eval.station.client.StationClient` (aiohttp), the rest of the graph by
the probe (poses, goals, another EF_t publisher). Every wait is on an event (a
message, a log line); timeouts only bound hangs.
"""
from __future__ import annotations

import json
import math
import time
from pathlib import Path

import aiohttp
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.qos import QoSProfile, ReliabilityPolicy

from bihap_eval.game.rules import GameConfig
from bihap_eval.station.client import StationClient, StationClientError

TARGET = "/bihap/end_effect_target"
RELIABLE = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)


def pose(yaw: float, frame: str = "world") -> PoseStamped:
    m = PoseStamped()
    m.header.frame_id = frame
    m.pose.orientation.z, m.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
    return m


def yaw_of(m: PoseStamped) -> float:
    q = m.pose.orientation
    return math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))


def start_station(launch_node, params: dict | None = None):
    node = launch_node("bihap_eval", "operator_station", params={"port": 0, **(params or {})})
    url = node.wait_for_output(r"serving (http://\S+/)", timeout=60.0).group(1)
    return node, url


def connect(url: str, **kw) -> StationClient:
    c = StationClient(url, **kw)
    c.connect(timeout=20.0)
    return c


def rejected(client: StationClient, raw: str | bytes, reason: str) -> dict:
    mark = client.mark()
    client.send_raw(raw)
    return client.wait_for(lambda m: m.get("type") == "rejected", 10.0, f"no rejection of {raw[:40]!r}", since=mark) \
        | {"expected": reason}


def test_state_input_validation_and_diagnostics(launch_node, probe):
    node, url = start_station(launch_node)
    ef_log = probe.subscribe(TARGET, PoseStamped, RELIABLE)
    diag = probe.subscribe("/diagnostics", DiagnosticArray)
    with connect(url) as page:
        cfg = page.config
        g = GameConfig()
        assert cfg["game"]["theta_s"] == pytest.approx(g.theta_s) and cfg["game"]["theta_n"] == pytest.approx(g.theta_n)
        assert 0 < cfg["game"]["white_radius"] < cfg["game"]["blue_radius"] < 1
        assert cfg["source"] == "page"
        page.wait_state(lambda s: True, 20.0, "no state message")          # subscribed: states flow

        # poses and goals from the graph reach the page: error 0.02 rad -> the white region
        pose_pub = probe.publisher("/bihap/object/pose", PoseStamped, 10, wait_for_subscribers=1)
        goal_pub = probe.publisher("/bihap/task/goal", PoseStamped, 10, wait_for_subscribers=1)
        s = None
        for _ in range(200):   # re-sent until seen: the station's best-effort pose subscription
            pose_pub.publish(pose(0.10))
            goal_pub.publish(pose(0.12))
            try:
                s = page.wait_state(lambda s: s["dot"]["error"] is not None
                                    and abs(s["dot"]["error"] - 0.02) < 1e-4, 0.5, "dot")
                break
            except StationClientError:
                continue
        assert s is not None, "the page never showed the published pose and goal"
        assert s["dot"]["region"] == "white" and s["dot"]["x"] < 0   # the cube is CW of the target: left

        # control, then EF_t from the page on the topic
        probe.wait_for_subscription_match(ef_log)
        page.send({"type": "claim"})
        page.wait_for(lambda m: m.get("type") == "control" and m["granted"], 10.0, "claim refused", since=0)
        page.send({"type": "input", "yaw": 0.3, "seq": 1})
        msg = ef_log.wait_for(1, 20.0, lambda m: abs(yaw_of(m) - 0.3) < 1e-6)[-1]
        assert msg.header.frame_id == "bihap_device_origin"
        page.wait_state(lambda s: s["page_seq"] == 1 and s["page_yaw"] == pytest.approx(0.3), 10.0, "input not shown")

        # bad messages: each dropped with its reason, counted, nothing published
        bad = [
            ("not json", "malformed"), ("[1, 2]", "malformed"), (b"\xff\xfe\x00", "malformed"),
            ('{"type": "input", "yaw": NaN}', "non_finite"), ('{"type": "input", "yaw": 1e999}', "non_finite"),
            ('{"type": "input", "yaw": -Infinity}', "non_finite"),
            ('{"type": "input", "yaw": 3.0}', "out_of_range"), ('{"type": "input", "yaw": "0.1"}', "schema"),
            ('{"type": "input"}', "schema"), ('{"type": "input", "yaw": 0.1, "x": 1}', "schema"),
            ('{"type": "bogus"}', "schema"), ('{"yaw": 0.1}', "schema"),
            (json.dumps({"type": "input", "yaw": 0.1, "pad": "x" * 2000}), "oversized"),
            ('{"type": "study", "action": "configure", "subject": "../../etc"}', "out_of_range"),
            ('{"type": "study", "action": "configure", "trials": 0}', "out_of_range"),
            ('{"type": "study", "action": "launch"}', "out_of_range"),
            ('{"type": "input", "yaw": 0.1, "seq": -1}', "out_of_range"),
        ]
        for raw, reason in bad:
            got = rejected(page, raw, reason)
            assert got["reason"] == reason, (raw, got)
        n_bad = len(bad)
        s = page.wait_state(lambda s: s["counters"]["rejected_total"] == n_bad, 10.0, "rejections not counted")
        assert s["counters"]["rejected"]["schema"] == sum(r == "schema" for _, r in bad)
        assert not [m for m in ef_log.snapshot() if abs(yaw_of(m) - 0.1) < 1e-9], "a rejected input was published"

        def diag_count(arr: DiagnosticArray) -> bool:
            return any(st.name.startswith("operator_station") and
                       any(kv.key == "rejected_total" and kv.value == str(n_bad) for kv in st.values)
                       for st in arr.status)
        diag.wait_for(1, 20.0, diag_count)

        # a frame over aiohttp's limit closes only that socket; the node and the first page go on
        with connect(url) as big:
            big.send_raw("x" * (70 * 1024))
            assert big.closed.wait(20.0) and big.close_code == 1009
        page.send({"type": "input", "yaw": -0.2})
        ef_log.wait_for(1, 20.0, lambda m: abs(yaw_of(m) + 0.2) < 1e-6)
    assert node.is_running()


def test_one_page_controls_the_others_watch_and_inputs_are_rate_limited(launch_node, probe):
    _node, url = start_station(launch_node, {"input_rate_limit": 1.0, "input_burst": 5})
    first, second = connect(url), connect(url)
    try:
        first.send({"type": "claim"})
        first.wait_for(lambda m: m.get("type") == "control" and m["granted"], 10.0, "first claim refused", since=0)
        mark = second.mark()
        second.send({"type": "claim"})
        reply = second.wait_for(lambda m: m.get("type") == "control", 10.0, "no reply to the claim", since=mark)
        assert not reply["granted"] and not reply["you"] and reply["controller"]
        assert rejected(second, '{"type": "input", "yaw": 0.2}', "not_controller")["reason"] == "not_controller"
        assert rejected(second, '{"type": "study", "action": "start"}', "not_controller")["reason"] == "not_controller"
        second.wait_state(lambda s: s["control"]["controller"] and not s["control"]["you"], 10.0, "not watching")
        # 50 inputs at once: the bucket lets 5 (+1/s) through, the rest is dropped and counted
        mark = first.mark()
        for i in range(50):
            first.send_nowait({"type": "input", "yaw": 0.001 * i})
        first.wait_for(lambda m: m.get("type") == "rejected" and m["reason"] == "rate_limited", 10.0,
                       "no rate limiting", since=mark)
        first.wait_state(lambda s: s["counters"]["rejected"].get("rate_limited", 0) >= 40, 10.0, "not counted")
        # the controller leaves: the watcher can take over
        first.close()
        second.wait_state(lambda s: s["control"]["controller"] is None, 10.0, "control not released")
        mark = second.mark()
        second.send({"type": "claim"})
        assert second.wait_for(lambda m: m.get("type") == "control", 10.0, "no reply", since=mark)["granted"]
    finally:
        first.close()
        second.close()


def test_a_device_bridge_makes_the_page_display_only(launch_node, probe):
    _node, url = start_station(launch_node)
    ef_log = probe.subscribe(TARGET, PoseStamped, RELIABLE)
    with connect(url) as page:
        page.send({"type": "claim"})
        page.wait_for(lambda m: m.get("type") == "control" and m["granted"], 10.0, "claim refused", since=0)
        bridge = probe.publisher(TARGET, PoseStamped, RELIABLE)      # another EF_t publisher: a bridge
        page.wait_state(lambda s: s["control"]["source"] == "device", 20.0, "the bridge was not noticed")
        t_switch = time.time()
        assert rejected(page, '{"type": "input", "yaw": 0.4}', "input_disabled")["reason"] == "input_disabled"
        marker = pose(0.777, frame="bridge")
        for _ in range(100):
            bridge.publish(marker)
            try:
                ef_log.wait_for(1, 0.5, lambda m: m.header.frame_id == "bridge")
                break
            except AssertionError:
                continue
        late = [m for m in ef_log.snapshot() if m.header.frame_id != "bridge"
                and m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 > t_switch]
        assert not late, "the station published EF_t while a bridge was the source"
        assert not [m for m in ef_log.snapshot() if abs(yaw_of(m) - 0.4) < 1e-9]


def test_remote_hosts_and_foreign_pages_are_refused(launch_node, probe):
    refused = launch_node("bihap_eval", "operator_station", params={"host": "0.0.0.0", "port": 0},
                          expected_exit={2})
    assert refused.wait(60.0) == 2
    assert "allow_remote" in refused.output()
    node, url = start_station(launch_node, {"host": "127.0.0.1"})
    # another web site's page (Origin) and a rebound host name (Host) are refused
    foreign = StationClient(url, origin="http://evil.example")
    try:
        with pytest.raises(aiohttp.WSServerHandshakeError) as exc:
            foreign.connect(timeout=20.0)
    finally:
        foreign.close()
    assert exc.value.status == 403
    import urllib.error
    import urllib.request
    req = urllib.request.Request(url, headers={"Host": "evil.example"})
    with pytest.raises(urllib.error.HTTPError) as http_exc:
        urllib.request.urlopen(req, timeout=20.0)
    assert http_exc.value.code == 403
    with connect(url, origin=url.rstrip("/")) as page:       # the station's own page is fine
        page.wait_state(lambda s: True, 20.0, "no state")
    # allowed with allow_remote, with a warning
    remote = launch_node("bihap_eval", "operator_station", params={"host": "0.0.0.0", "port": 0, "allow_remote": True})
    remote.wait_for_output(r"non-loopback", timeout=60.0)
    assert node.is_running()


def test_a_trial_is_recorded_and_ctrl_c_closes_its_bag(launch_node, probe, tmp_path):
    """Start a trial from the page (the game node is real, the cube's poses come from the probe);
    SIGINT while it records: the station exits 0 and the bag is complete, marked interrupted."""
    import threading

    from bihap_eval.bags.storage import BagReader, read_custom_data

    launch_node("bihap_eval", "game", params={"trigger": "pose", "trial_duration": 600.0})
    station, url = start_station(launch_node, {"study_dir": str(tmp_path / "study"), "countdown": 0.2,
                                               "subject": "K1", "condition": "off", "trials": 2})
    pose_pub = probe.publisher("/bihap/object/pose", PoseStamped, 10)
    stop = threading.Event()

    def cube() -> None:   # the sim's 25 Hz poses, stamped now
        wake = threading.Event()
        while not stop.is_set():
            m = pose(0.05)
            m.header.stamp = probe.node.get_clock().now().to_msg()
            pose_pub.publish(m)
            wake.wait(0.04)

    feeder = threading.Thread(target=cube, daemon=True)
    feeder.start()
    try:
        with connect(url) as page:
            page.send({"type": "claim"})
            page.wait_for(lambda m: m.get("type") == "control" and m["granted"], 10.0, "claim refused", since=0)
            page.wait_state(lambda s: s["study"].get("game_ready"), 30.0, "the station did not hear the game")
            page.send({"type": "study", "action": "start"})
            s = page.wait_state(lambda s: s["study"]["phase"] == "running" and s["score"] is not None
                                and s["score"]["trial"] == s["study"]["game_trial"], 30.0, "the trial did not run")
            bag = Path(s["study"]["bag"])
            assert bag.parent.name == "K1" and bag.name.startswith("K1_discrete_fb-off_t1_")
            # the page only displays the feedback state: condition off without a device hides the cues
            assert s["study"]["condition"] == "off"
    finally:
        stop.set()
        feeder.join(2.0)
    assert station.stop() == 0
    meta = json.loads(read_custom_data(bag)["bihap.station.trial"])
    assert meta["outcome"] == "interrupted" and meta["subject"] == "K1" and meta["condition"] == "off"
    assert meta["seed"] == 0 and meta["trial"] == 1 and meta["game_config"]["trial_duration"] == 60.0
    assert read_custom_data(bag)["bihap.operators"] == "people"
    topics = BagReader(bag).topics()
    assert topics["/bihap/game/score"].count > 0 and topics["/bihap/object/pose"].count > 0
