"""rosbag2 fidelity: bags as each rosbag2 version writes them (made by `rosbags`), replayed to real subscribers.

Bags of metadata v5 (Humble: QoS as integers), v8 (Iron) and v9 (Jazzy), uncompressed or with zstd
MCAP chunks, single-file or split, go through `play_node` to one subscriber per QoS profile; every
message must arrive, in order, from a publisher offering the recorded QoS, with the recorded
intervals. Structurally wrong metadata.yaml files must each give one error line and a non-zero exit.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from rclpy.duration import Duration
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import CompressionFormat, CompressionMode, StoragePlugin, Writer
from std_msgs.msg import String

from ctr_description.node_params import NodeConfigError
from ctr_teleop.bags import BagError, BagWriter, open_bag
from ctr_teleop.bags.cli import main as cli
from ctr_teleop.bags.mcap_io import scan_file
from ctr_teleop.bags.playback import PlaybackOptions, play, subscribers_needed, wait_for_subscribers
from ctr_teleop.bags.qos import INFINITE_NS, parse_profiles, replay_offer
from ctr_teleop.bags.reader import RawMessage
from ctr_teleop.bags.typedefs import serialize, typestore
from ctr_teleop.play_node import PlayNode, legacy_remaps

TS = typestore()
STR = "std_msgs/msg/String"
T0 = 1_700_000_000_000_000_000
INF = QosTime(9223372036, 854775807)


def _qos(rel: int, dur: int, deadline: QosTime = INF, lifespan: QosTime = INF, liv: int = 1,
         lease: QosTime = INF) -> Qos:
    return Qos(QosHistory.KEEP_LAST, 10, QosReliability(rel), QosDurability(dur), deadline, lifespan,
               QosLiveliness(liv), lease, False)


# topic -> (recorded offer, what the test subscriber requests); each is compatible only with the recorded offer
PROFILES = {
    "/reliable": (_qos(1, 2), QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)),
    "/latched": (_qos(1, 1), QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,
                                        durability=DurabilityPolicy.TRANSIENT_LOCAL)),
    "/best_effort": (_qos(2, 2), QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)),
    "/deadline": (_qos(1, 2, QosTime(2, 0), QosTime(10, 0), 1, QosTime(5, 0)),
                  QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE, deadline=Duration(seconds=3),
                             liveliness=LivelinessPolicy.AUTOMATIC, liveliness_lease_duration=Duration(seconds=6))),
}
N = 48  # messages, round-robin over the topics, at irregular recorded intervals of 8-32 ms
STEPS = np.random.default_rng(7).integers(8, 33, N - 1) * 1_000_000
TIMES = [T0, *(T0 + np.cumsum(STEPS)).tolist()]
TOPICS = list(PROFILES)


def messages() -> list[tuple[str, int, str]]:
    return [(TOPICS[i % len(TOPICS)], int(t), f"m{i}") for i, t in enumerate(TIMES)]


def rosbags_bag(path: Path, version: int, zstd: bool = False, msgs: list | None = None) -> Path:
    """A bag written by rosbags (v8/v9 as Iron/Jazzy write them; v5 = a v8 bag with Humble's metadata)."""
    w = Writer(path, version=9 if version >= 9 else 8, storage_plugin=StoragePlugin.MCAP)
    if zstd:
        w.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)  # zstd MCAP chunks
    with w:
        conns = {t: w.add_connection(t, STR, typestore=TS, offered_qos_profiles=[PROFILES[t][0]]) for t in TOPICS}
        for topic, t, text in msgs if msgs is not None else messages():
            w.write(conns[topic], t, serialize(TS.types[STR](data=text), STR))
    if version < 8:  # Humble (v5): no custom_data, ros_distro or type hashes; QoS strings with integers
        meta_path = path / "metadata.yaml"
        doc = yaml.safe_load(meta_path.read_text())
        info = doc["rosbag2_bagfile_information"]
        info["version"] = version
        for key in ("custom_data", "ros_distro"):
            info.pop(key, None)
        for entry in info["topics_with_message_count"]:
            entry["topic_metadata"].pop("type_description_hash", None)
        meta_path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def split_bag(path: Path, version: int, zstd: bool) -> Path:
    """Two rosbags-written files joined into one split bag (`<bag>_0.mcap`, `<bag>_1.mcap`) as rosbag2 splits."""
    msgs = messages()
    parts = [rosbags_bag(path.parent / f"part{i}", version, zstd, half)
             for i, half in enumerate((msgs[:N // 2], msgs[N // 2:]))]
    path.mkdir()
    docs = [yaml.safe_load((p / "metadata.yaml").read_text())["rosbag2_bagfile_information"] for p in parts]
    info = docs[0]
    names = []
    for i, (p, d) in enumerate(zip(parts, docs, strict=True)):
        names.append(f"{path.name}_{i}.mcap")
        shutil.move(p / d["relative_file_paths"][0], path / names[-1])
        d["files"][0]["path"] = names[-1]
    info["relative_file_paths"] = names
    info["files"] = [d["files"][0] for d in docs]
    info["message_count"] = N
    info["duration"] = {"nanoseconds": TIMES[-1] - TIMES[0]}
    for a, b in zip(info["topics_with_message_count"], docs[1]["topics_with_message_count"], strict=True):
        a["message_count"] += b["message_count"]
    (path / "metadata.yaml").write_text(yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False))
    return path


VARIANTS = {
    "v5": lambda p: rosbags_bag(p, 5),
    "v8-zstd": lambda p: rosbags_bag(p, 8, zstd=True),
    "v9": lambda p: rosbags_bag(p, 9),
    "v9-zstd-split": lambda p: split_bag(p, 9, zstd=True),
    "v5-split": lambda p: split_bag(p, 5, zstd=False),
}


def _offered(probe, topic: str):
    infos = [i for i in probe.get_publishers_info_by_topic(topic) if i.node_name == "ctr_player"]
    return infos[0].qos_profile if infos else None


def _replay(ros, bag: Path) -> tuple[dict, dict, list[float]]:
    """Play `bag` to one subscriber per profile; (received per topic, offered QoS per topic, interval errors ms)."""
    probe = ros.node(f"probe_{time.monotonic_ns()}")
    # a previous attempt's player may outlive its destroy_node() by one executor wait; its latched
    # publisher would replay its history to this probe, so wait until the graph shows it gone
    assert ros.wait_for(lambda: all(_offered(probe, t) is None for t in TOPICS), timeout=10)
    got: dict[str, list[tuple[int, str]]] = {t: [] for t in TOPICS}
    for t in TOPICS:
        probe.create_subscription(String, t, lambda m, t=t: got[t].append((time.monotonic_ns(), m.data)),
                                  PROFILES[t][1])
    player = ros.add(PlayNode([str(bag), "--wait-for-subscribers", "1", "--wait-timeout", "20"],
                              context=ros.context, parameter_overrides=[Parameter("start_delay", value=0.2)]))
    assert ros.wait_for(player.done.is_set, timeout=30)
    ros.wait_for(lambda: sum(map(len, got.values())) >= N, timeout=2)
    offered = {t: _offered(probe, t) for t in TOPICS}
    assert not player.unmatched
    recv = sorted((t_ns, int(text[1:])) for v in got.values() for t_ns, text in v)
    errors = []
    if len(recv) == N:
        errors = _interval_errors(recv)
    ros.remove(player)
    ros.remove(probe)
    return got, offered, list(errors)


def _interval_errors(recv: list[tuple[int, int]]) -> np.ndarray:
    """|received interval - recorded interval| (ms) of (receive ns, message index) pairs sorted by receipt."""
    got_t = np.array([t for t, _ in recv], dtype=np.int64)
    rec_t = np.array([TIMES[i] for _, i in recv], dtype=np.int64)
    return np.abs(np.diff(got_t) - np.diff(rec_t)) * 1e-6


def _reference(ros) -> np.ndarray:
    """Interval errors (ms) of a plain publisher that sleeps to the recorded times, to a probe in this harness.

    The machine's present timing floor, measured side by side with each replay: on these shared
    2-core machines a loaded minute puts several ms on every interval, whoever publishes.
    """
    probe = ros.node(f"ref_probe_{time.monotonic_ns()}")
    pub_node = ros.node(f"ref_pub_{time.monotonic_ns()}")
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    got: list[tuple[int, int]] = []
    probe.create_subscription(String, "/interval_reference",
                              lambda m: got.append((time.monotonic_ns(), int(m.data[1:]))), qos)
    pub = pub_node.create_publisher(String, "/interval_reference", qos)
    assert ros.wait_for(lambda: pub.get_subscription_count() >= 1, timeout=10)
    t0 = time.monotonic_ns()
    for i, t_rec in enumerate(TIMES):
        time.sleep(max(0.0, (t0 + t_rec - TIMES[0] - time.monotonic_ns()) * 1e-9))
        pub.publish(String(data=f"r{i}"))
    ros.wait_for(lambda: len(got) >= N, timeout=2)
    ros.remove(pub_node)
    ros.remove(probe)
    return _interval_errors(got) if len(got) == N else np.zeros(N - 1)  # lost: no allowance for load


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_rosbag2_versions_replay_every_message_with_recorded_qos_and_timing(ros, tmp_path, variant):
    bag = VARIANTS[variant](tmp_path / "bag")
    info = open_bag(bag).info
    assert info.complete and info.message_count == N
    assert {t.name: t.offered_qos_profiles[0]["durability"] for t in info.topics}["/latched"] == "transient_local"
    for attempt in range(4):  # the timing bar is retried: this machine's 2 cores are shared
        ref = _reference(ros)
        got, offered, errors = _replay(ros, bag)
        for t in TOPICS:  # every message, in order, on every profile
            assert [text for _, text in got[t]] == [f"m{i}" for i in range(N) if TOPICS[i % len(TOPICS)] == t], t
        for t, (rec, _) in PROFILES.items():  # a publisher offering exactly the recorded QoS
            q = offered[t]
            assert q is not None, t
            assert int(q.reliability) == rec.reliability.value and int(q.durability) == rec.durability.value, t
            assert int(q.liveliness) == rec.liveliness.value, t
            for name in ("deadline", "lifespan", "liveliness_lease_duration"):
                want = getattr(rec, name)
                want_ns = min(INFINITE_NS, want.sec * 10**9 + want.nsec)
                assert getattr(q, name).nanoseconds == want_ns, (t, name)
        abs_err = np.abs(errors)
        med, p90, worst = np.median(abs_err), np.percentile(abs_err, 90), abs_err.max()
        ref_med, ref_p90 = np.median(ref), np.percentile(ref, 90)
        print(f"{variant} attempt {attempt}: {N} msgs, interval error |median| {med:.3f} ms, "
              f"p90 {p90:.3f} ms, max {worst:.3f} ms; a sleeping publisher beside it: median {ref_med:.3f} ms, "
              f"p90 {ref_p90:.3f} ms")
        # 1 ms / 2 ms on a quiet machine; on a loaded one, no worse than twice what plain sleeps achieve
        # (a player ignoring the recorded times would be off by the 8-32 ms intervals themselves)
        if med < max(1.0, 2 * ref_med) and p90 < max(2.0, 2 * ref_p90):
            break
    else:
        pytest.fail(f"{variant}: replay intervals off the recorded ones: median {med:.2f} ms, p90 {p90:.2f} ms "
                    f"(a sleeping publisher: median {ref_med:.2f} ms, p90 {ref_p90:.2f} ms)")


# --- malformed metadata --------------------------------------------------------------------
def _mutate(info: dict, how: str) -> None:
    tm = info["topics_with_message_count"][0]
    changes = {
        "version-text": lambda: info.update(version="nine"),
        "version-bool": lambda: info.update(version=True),
        "version-list": lambda: info.update(version=[9]),
        "version-future": lambda: info.update(version=42),
        "paths-string": lambda: info.update(relative_file_paths="bag.mcap"),
        "paths-ints": lambda: info.update(relative_file_paths=[3]),
        "topics-mapping": lambda: info.update(topics_with_message_count={"a": 1}),
        "topic-entry-string": lambda: info.update(topics_with_message_count=["x"]),
        "no-topic-metadata": lambda: tm.pop("topic_metadata"),
        "no-topic-name": lambda: tm["topic_metadata"].pop("name"),
        "count-text": lambda: tm.update(message_count="many"),
        "qos-not-list": lambda: tm["topic_metadata"].update(offered_qos_profiles={"history": 1}),
        "qos-missing-deadline": lambda: tm["topic_metadata"]["offered_qos_profiles"][0].pop("deadline"),
        "qos-deadline-text": lambda: tm["topic_metadata"]["offered_qos_profiles"][0].update(deadline="2s"),
        "duration-int": lambda: info.update(duration=5),
        "starting-time-missing": lambda: info["starting_time"].pop("nanoseconds_since_epoch"),
        "files-entry-string": lambda: info.update(files=["bag.mcap"]),
        "file-duration-text": lambda: info["files"][0].update(duration={"nanoseconds": "long"}),
        "custom-data-list": lambda: info.update(custom_data=["a"]),
        "distro-int": lambda: info.update(ros_distro=9),
    }
    changes[how]()


BAD = ["version-text", "version-bool", "version-list", "version-future", "paths-string", "paths-ints",
       "topics-mapping", "topic-entry-string", "no-topic-metadata", "no-topic-name", "count-text", "qos-not-list",
       "qos-missing-deadline", "qos-deadline-text", "duration-int", "starting-time-missing", "files-entry-string",
       "file-duration-text", "custom-data-list", "distro-int"]


def test_structurally_wrong_metadata_gives_one_line_and_nonzero_exit(ros, tmp_path, capsys):
    good = rosbags_bag(tmp_path / "good", 9)
    for how in BAD:
        bag = tmp_path / how
        shutil.copytree(good, bag)
        doc = yaml.safe_load((bag / "metadata.yaml").read_text())
        _mutate(doc["rosbag2_bagfile_information"], how)
        (bag / "metadata.yaml").write_text(yaml.safe_dump(doc))
        for cmd in (["info", str(bag)], ["report", str(bag), "-o", str(tmp_path / "rep")]):
            rc = cli(cmd)
            out = capsys.readouterr()
            lines = out.err.strip().splitlines()
            assert rc != 0 and len(lines) == 1 and lines[0].startswith("error: ") and str(bag) in lines[0], \
                (how, cmd[0], out.err)
            assert "Traceback" not in out.err + out.out
        with pytest.raises(NodeConfigError) as exc:  # play_node refuses it before publishing anything
            PlayNode([str(bag)], context=ros.context)
        assert "\n" not in str(exc.value), (how, str(exc.value))
    # the whole executable: one line on stderr, exit status 2
    bag = tmp_path / "version-text"
    r = subprocess.run([sys.executable, "-m", "ctr_teleop.play_node", str(bag)], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "version" in r.stderr, r.stderr


def test_v4_to_v8_integer_qos_and_foxy_infinities_decode_as_rosbag2_does():
    v8 = ("- history: 1\n  depth: 10\n  reliability: 1\n  durability: 1\n  deadline: {sec: 2, nsec: 0}\n"
          "  lifespan: {sec: 2147483647, nsec: 4294967295}\n  liveliness: 3\n"
          "  liveliness_lease_duration: {sec: 2147483647, nsec: 2147483647}\n  avoid_ros_namespace_conventions: false")
    (q,) = parse_profiles(v8)
    assert (q.reliability, q.durability, q.liveliness) == ("reliable", "transient_local", "manual_by_topic")
    assert q.deadline_ns == 2 * 10**9 and q.lifespan_ns == INFINITE_NS and q.lease_ns == INFINITE_NS
    (q9,) = parse_profiles(yaml.safe_load(v8.replace("reliability: 1", "reliability: best_effort")
                                          .replace("history: 1", "history: keep_last")
                                          .replace("durability: 1", "durability: volatile")
                                          .replace("liveliness: 3", "liveliness: automatic")))
    assert (q9.reliability, q9.durability, q9.liveliness) == ("best_effort", "volatile", "automatic")
    assert replay_offer([q, q]) == (q, False)
    mixed, is_mixed = replay_offer([q, q9])
    assert is_mixed and mixed.reliability == "reliable" and mixed.durability == "volatile"
    with pytest.raises(BagError, match="deadline"):
        parse_profiles([{"history": 1, "depth": 1, "reliability": 1, "durability": 1, "lifespan": {},
                         "liveliness": 1, "liveliness_lease_duration": {}}])


# --- single files, info, clock start, waiting, remapping ------------------------------------
def test_complete_single_mcap_files_are_not_reported_unclosed(tmp_path, capsys):
    ours = tmp_path / "ours"
    w = BagWriter(ours)
    w.add_topic("/chatter", STR, [])
    w.write("/chatter", T0, serialize(TS.types[STR](data="x"), STR))
    w.close()
    theirs = rosbags_bag(tmp_path / "theirs", 9, zstd=True)
    for f in (next(ours.glob("*.mcap")), next(theirs.glob("*.mcap"))):
        bag = open_bag(f)
        assert bag.info.complete and bag.info.message_count in (1, N)
        assert len(list(bag.messages())) == bag.info.message_count
        assert cli(["info", str(f)]) == 0
        out = capsys.readouterr().out
        assert "WARNING" not in out and "recover" not in out
    # Jazzy's channel metadata: offered_qos_profiles and topic_type_hash
    (ch,) = scan_file(next(ours.glob("*.mcap"))).channels.values()
    assert ch.metadata["topic_type_hash"].startswith("RIHS01_")
    # ctr-bag info: the distro recorded and the bag folder's size (metadata.yaml included)
    assert cli(["info", str(theirs)]) == 0
    out = capsys.readouterr().out
    assert "ROS Distro:        rosbags" in out
    assert open_bag(theirs).info.size == sum(f.stat().st_size for f in theirs.iterdir())
    assert cli(["info", str(ours)]) == 0 and "ROS Distro:        jazzy" in capsys.readouterr().out


def test_cut_zstd_chunk_is_named_as_such(tmp_path, capsys):
    bag = rosbags_bag(tmp_path / "z", 9, zstd=True)
    f = next(bag.glob("*.mcap"))
    data = f.read_bytes()
    chunk = data.index(b"\x06", 8)  # the first chunk (rosbags writes schemas and channels before it)
    assert data[chunk + 1 + 8 * 4 + 4:].startswith(b"\x04\x00\x00\x00zstd")
    f.write_bytes(data[:chunk + 80])  # cut inside its compressed records
    (bag / "metadata.yaml").unlink()
    cli(["recover", str(bag)])
    out = capsys.readouterr()
    assert "zstd-compressed: none of its records can be read" in out.out + out.err


def test_playback_clock_starts_when_the_first_message_is_ready():
    class Clock:
        t = 50.0

        def now(self):
            return self.t

        def sleep(self, dt):
            self.t += dt

    clk = Clock()
    msgs = [RawMessage("/a", STR, T0 + i * 10_000_000, b"") for i in range(5)]

    def slow_open():
        clk.t += 0.3  # opening the reader takes 300 ms
        yield from msgs

    out = []
    stats = play(slow_open, T0, PlaybackOptions(loop=True), lambda _, m: out.append(clk.t), None,
                 lambda: len(out) >= 10, now=clk.now, sleep=clk.sleep)
    walls = np.array(out)
    assert stats.max_lateness == 0.0
    np.testing.assert_allclose(np.diff(walls[:5]), 0.01, atol=1e-9)
    np.testing.assert_allclose(np.diff(walls[5:]), 0.01, atol=1e-9)  # the loop restart too


def test_wait_for_subscribers_counts_topics_and_times_out():
    need = subscribers_needed(["/a", "/b"], 2, ["/b"])
    assert need == {"/a": 2, "/b": 2}
    assert subscribers_needed(["/a", "/b"], 0, ["b"]) == {"/b": 1}
    with pytest.raises(BagError, match="not a played topic"):
        subscribers_needed(["/a"], 0, ["/c"])
    t = [0.0]
    counts = {"/a": 0, "/b": 2}

    def sleep(dt):
        t[0] += dt
        if t[0] > 1.0:
            counts["/a"] = 2

    assert wait_for_subscribers(counts.get, need, 5.0, now=lambda: t[0], sleep=sleep) == {}
    assert 1.0 < t[0] < 1.1
    assert wait_for_subscribers(lambda _: 0, need, 0.5, now=lambda: t[0], sleep=sleep) == {"/a": 0, "/b": 0}


def test_play_node_waits_for_a_late_subscriber_and_remaps_with_ros_args(ros, tmp_path):
    bag = rosbags_bag(tmp_path / "bag", 9)
    got: list[str] = []
    player = ros.add(PlayNode([str(bag), "--topics", "reliable", "--wait-for-topics", "/rig/reliable"],
                              context=ros.context, cli_args=["--ros-args", "-r", "reliable:=/rig/reliable"],
                              parameter_overrides=[Parameter("start_delay", value=0.0)]))
    time.sleep(1.5)  # a subscriber that turns up late still gets everything
    assert not player.done.is_set() and player.stats.published == 0
    probe = ros.node("late")
    probe.create_subscription(String, "/rig/reliable", lambda m: got.append(m.data), PROFILES["/reliable"][1])
    assert ros.wait_for(player.done.is_set, timeout=20)
    assert ros.wait_for(lambda: len(got) == N // 4, timeout=2)
    assert got == [f"m{i}" for i in range(0, N, 4)]


def test_legacy_remap_outside_ros_args_is_refused_with_the_standard_form(tmp_path):
    assert legacy_remaps(["bag", "a:=b", "--ros-args", "-r", "c:=d"]) == ["a:=b"]
    r = subprocess.run([sys.executable, "-m", "ctr_teleop.play_node", str(tmp_path), "a:=/b"], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "--ros-args -r" in r.stderr, r.stderr


def test_schema_text_is_what_rosbag2_writes_from_the_installed_msg_files():
    from ctr_teleop.bags.typedefs import message_definition

    text, enc = message_definition("geometry_msgs/msg/PoseStamped")
    assert enc == "ros2msg" and text.startswith("# A Pose with reference coordinate frame and timestamp\n")
    heads = [line[5:] for line in text.splitlines() if line.startswith("MSG: ")]  # sorted deps, depth first
    assert heads == ["geometry_msgs/Pose", "geometry_msgs/Point", "geometry_msgs/Quaternion", "std_msgs/Header",
                     "builtin_interfaces/Time"]
