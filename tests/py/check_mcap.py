"""Reads a run folder's run.mcap with the MCAP format's own Python reader and checks it
against the folder's telemetry.csv, events.jsonl, summary.json and controller files: an
implementation that shares no code with earshot's writer (tests/mcap.rs runs it).

With LAYOUT (foxglove/earshot-layout.json), also checks that every topic, field and frame
the layout's panels name is in the run, and that its panel tree and configs agree.

Usage: check_mcap.py RUN_DIR [LAYOUT]   (prints a JSON report; exits 1 at the first mismatch)
"""

import csv
import json
import math
import sys
from pathlib import Path

from mcap.decoder import DecoderFactory as McapDecoderFactory
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory


class JsonDecoderFactory(McapDecoderFactory):
    """JSON messages (earshot's own channels) decode to dicts."""

    def decoder_for(self, message_encoding, schema):
        return json.loads if message_encoding == "json" else None


SCHEMAS = {
    "/tf": ("foxglove.FrameTransforms", "protobuf"),
    "/earshot/odom": ("foxglove.PoseInFrame", "protobuf"),
    "/earshot/leader": ("foxglove.PoseInFrame", "protobuf"),
    "/earshot/follower": ("foxglove.PoseInFrame", "protobuf"),
    "/earshot/truth": ("foxglove.PoseInFrame", "protobuf"),
    "/earshot/ears": ("earshot.Ears", "json"),
    "/earshot/state": ("earshot.State", "json"),
    "/earshot/events": ("foxglove.Log", "protobuf"),
    "/earshot/trails": ("foxglove.SceneUpdate", "protobuf"),
}

# What the 3D panel draws, of the schemas earshot writes.
DRAWABLE = {"foxglove.PoseInFrame", "foxglove.SceneUpdate", "foxglove.FrameTransforms"}


def fail(msg):
    print(f"check_mcap: {msg}", file=sys.stderr)
    sys.exit(1)


def yaw(q):
    return 2.0 * math.atan2(q.z, q.w)


def ang_close(a, b, tol):
    d = (a - b + math.pi) % (2 * math.pi) - math.pi
    return abs(d) <= tol


def close_pose(what, i, pose, x, y, th, frame_got, frame_want):
    if frame_got != frame_want:
        fail(f"{what} tick {i}: frame {frame_got!r}, telemetry's is {frame_want!r}")
    p = pose.position
    # telemetry.csv prints 4 decimals of metres and 5 of radians
    if abs(p.x - x) > 6e-5 or abs(p.y - y) > 6e-5 or abs(p.z) > 0:
        fail(f"{what} tick {i}: ({p.x}, {p.y}) vs telemetry ({x}, {y})")
    if not ang_close(yaw(pose.orientation), th, 6e-6):
        fail(f"{what} tick {i}: yaw {yaw(pose.orientation)} vs telemetry {th}")
    q = pose.orientation
    if abs(q.x) > 0 or abs(q.y) > 0 or abs(q.x**2 + q.y**2 + q.z**2 + q.w**2 - 1) > 1e-12:
        fail(f"{what} tick {i}: not a unit yaw quaternion: {q}")


def check_trails(rows, trails, scene_frame):
    """The trail entities, joined in order, retrace each robot's telemetry path (all but
    the last second, not yet drawn); each segment starts where the one before ended."""
    paths = {"leader": [], "follower": []}
    seen = set()
    for _, upd in trails:
        for e in upd.entities:
            if e.id in seen:
                fail(f"/earshot/trails: entity {e.id} sent twice")
            seen.add(e.id)
            if e.frame_id != scene_frame:
                fail(f"/earshot/trails: {e.id} in {e.frame_id!r}, the scene is in {scene_frame!r}")
            who = e.id.rsplit("-", 1)[0]
            pts = [(p.x, p.y) for p in e.lines[0].points]
            if paths[who] and paths[who][-1] != pts[0]:
                fail(f"/earshot/trails: {e.id} starts at {pts[0]}, the last ended at {paths[who][-1]}")
            paths[who].extend(pts if not paths[who] else pts[1:])
    for who in paths:
        want = [(float(r[f"{who}_x_m"]), float(r[f"{who}_y_m"])) for r in rows if r[f"{who}_x_m"] != ""]
        got = paths[who]
        if not got or len(got) > len(want) or len(want) - len(got) > 12:
            fail(f"/earshot/trails: {len(got)} {who} points, telemetry has {len(want)}")
        for i, (a, b) in enumerate(zip(got, want)):
            if abs(a[0] - b[0]) > 6e-5 or abs(a[1] - b[1]) > 6e-5:
                fail(f"/earshot/trails: {who} point {i} {a}, telemetry {b}")
    return len(paths["follower"])


def field(msg, path):
    for k in path:
        if not isinstance(msg, dict) or k not in msg:
            return None
        msg = msg[k]
    return msg


def check_layout(layout_path, topics, by_topic, frames):
    """Every panel of the layout names only what the run holds."""
    layout = json.load(open(layout_path))
    configs = layout["configById"]

    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node["first"]) + leaves(node["second"])

    tree = leaves(layout["layout"])
    if sorted(tree) != sorted(configs):
        fail(f"layout: panels in the tree {sorted(tree)}, configured {sorted(configs)}")
    refs = 0
    for pid, cfg in configs.items():
        kind = pid.split("!")[0]
        named = []
        if kind in ("Plot", "StateTransitions"):
            named = [p["value"] for p in cfg["paths"]]
        elif kind == "RosOut":
            named = [cfg["topicToRender"]]
            if topics.get(cfg["topicToRender"], ("",))[0] != "foxglove.Log":
                fail(f"layout {pid}: {cfg['topicToRender']} is not a foxglove.Log channel")
        elif kind == "3D":
            for t in cfg["topics"]:
                if t not in topics or topics[t][0] not in DRAWABLE:
                    fail(f"layout {pid}: topic {t} is not a drawable channel of the run")
                refs += 1
            for f in [cfg["followTf"]] + [k.split(":", 1)[1] for k in cfg["transforms"]]:
                if f not in frames:
                    fail(f"layout {pid}: frame {f!r} not in /tf (frames {sorted(frames)})")
                refs += 1
        else:
            fail(f"layout {pid}: a panel kind this check does not know")
        for v in named:
            topic, *path = v.split(".")
            if topic not in topics:
                fail(f"layout {pid}: {v}: no channel {topic}")
            if path and not any(field(m, path) is not None for _, m in by_topic.get(topic, [])):
                fail(f"layout {pid}: {v}: no message of {topic} has {'.'.join(path)}")
            refs += 1
    return refs


def main(run_dir, layout=None):
    d = Path(run_dir)
    rows = list(csv.DictReader(open(d / "telemetry.csv")))
    summary = json.load(open(d / "summary.json"))
    events = [json.loads(l) for l in open(d / "events.jsonl") if l.strip()]
    if summary["ticks"] != len(rows):
        fail(f"summary has {summary['ticks']} ticks, telemetry {len(rows)} rows")
    with open(d / "run.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory(), JsonDecoderFactory()])
        s = reader.get_summary()
        if s is None:
            fail("run.mcap has no summary: the writer never finished it")
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        if "earshot" not in meta:
            fail(f"no 'earshot' metadata record (got {list(meta)})")
        origin = 0 if meta["earshot"]["time"] == "loop" else None
        scene_frame = meta["earshot"]["scene_frame"]
        topics = {}
        for c in s.channels.values():
            sch = s.schemas[c.schema_id]
            topics[c.topic] = (sch.name, c.message_encoding, sch.encoding)
        for t, (name, enc) in SCHEMAS.items():
            if t not in topics:
                fail(f"channel {t} missing (channels: {sorted(topics)})")
            if topics[t][:2] != (name, enc):
                fail(f"channel {t}: {topics[t]}, want {(name, enc)}")
        counts = {s.channels[k].topic: v for k, v in s.statistics.channel_message_counts.items()}
        by_topic = {t: [] for t in SCHEMAS}
        for sch, ch, msg, dec in reader.iter_decoded_messages():
            if ch.topic in by_topic:
                by_topic[ch.topic].append((msg.log_time, dec))
        attachments = {a.name: a.data for a in reader.iter_attachments()}
    n = len(rows)
    for t in ["/tf", "/earshot/odom", "/earshot/ears", "/earshot/state"]:
        if len(by_topic[t]) != n or counts.get(t) != n:
            fail(f"{t}: {len(by_topic[t])} messages (statistics {counts.get(t)}), {n} ticks")
    for t, col in [("/earshot/leader", "leader_x_m"), ("/earshot/follower", "follower_x_m"), ("/earshot/truth", "true_x_m")]:
        want = sum(1 for r in rows if r[col] != "")
        if len(by_topic[t]) != want:
            fail(f"{t}: {len(by_topic[t])} messages, telemetry has {want} rows with {col}")
    code_ticks = 0
    for i, r in enumerate(rows):
        t_ns = by_topic["/earshot/state"][i][0]
        if origin is not None and abs(t_ns - round(float(r["t_s"]) * 1e9)) > 600_000:
            fail(f"tick {i}: log time {t_ns} ns, telemetry t_s {r['t_s']}")
        for topic in ["/tf", "/earshot/odom", "/earshot/ears"]:
            if by_topic[topic][i][0] != t_ns:
                fail(f"tick {i}: {topic} logged at {by_topic[topic][i][0]}, state at {t_ns}")
        odom = by_topic["/earshot/odom"][i][1]
        close_pose("odom", i, odom.pose, float(r["odom_x_m"]), float(r["odom_y_m"]), float(r["odom_yaw_rad"]), odom.frame_id, "odom")
        tf = {(x.parent_frame_id, x.child_frame_id): x for x in by_topic["/tf"][i][1].transforms}
        b = tf.get(("odom", "base_link"))
        if b is None:
            fail(f"tick {i}: /tf has no odom → base_link ({list(tf)})")
        if (b.translation.x, b.translation.y) != (odom.pose.position.x, odom.pose.position.y):
            fail(f"tick {i}: odom → base_link {b.translation} is not /earshot/odom")
        if r["leader_x_m"] != "":
            lead = by_topic["/earshot/leader"][i][1]
            fol = by_topic["/earshot/follower"][i][1]
            close_pose("leader", i, lead.pose, float(r["leader_x_m"]), float(r["leader_y_m"]), float(r["leader_yaw_rad"]), lead.frame_id, scene_frame)
            close_pose("follower", i, fol.pose, float(r["follower_x_m"]), float(r["follower_y_m"]), float(r["follower_yaw_rad"]), fol.frame_id, scene_frame)
            if ("odom", "leader") not in tf:
                fail(f"tick {i}: the leader is known but /tf has no odom → leader")
        if r["true_x_m"] != "":
            tr = by_topic["/earshot/truth"][i][1]
            close_pose("truth", i, tr.pose, float(r["true_x_m"]), float(r["true_y_m"]), float(r["true_yaw_rad"]), tr.frame_id, "odom")
        ears = by_topic["/earshot/ears"][i][1]
        if r["left"] == "":
            if ears["fresh"] or ears["left"] is not None:
                fail(f"tick {i}: telemetry has no ears, /earshot/ears {ears}")
        elif abs(ears["left"] - float(r["left"])) > 6e-6 or abs(ears["right"] - float(r["right"])) > 6e-6:
            fail(f"tick {i}: ears {ears} vs telemetry {r['left']}, {r['right']}")
        # The leader's code as heard: in both, or in neither.
        code = ears.get("code")
        if (r.get("code_left_db", "") == "") != (code is None):
            fail(f"tick {i}: code {code} vs telemetry {r.get('code_left_db')!r}")
        if code is not None:
            code_ticks += 1
            for k in ("left_db", "right_db", "snr_db"):
                if abs(code[k] - float(r["code_" + k])) > 6e-3:
                    fail(f"tick {i}: code {k} {code[k]} vs telemetry {r['code_' + k]}")
            if abs(code["balance_db"] - (code["left_db"] - code["right_db"])) > 1e-9:
                fail(f"tick {i}: code balance {code['balance_db']} is not left − right")
            if abs(code["itd_ms"] - float(r["code_itd_ms"])) > 6e-5:
                fail(f"tick {i}: code itd {code['itd_ms']} vs telemetry {r['code_itd_ms']}")
        st = by_topic["/earshot/state"][i][1]
        if st["action"] != r["action"] or st["controller"] != r["controller"]:
            fail(f"tick {i}: state {st} vs telemetry {r['action']}, {r['controller']}")
        if abs(st["observer_score"] - float(r["observer_score"])) > 6e-4 or abs(st["speed_m_s"] - float(r["speed_m_s"])) > 6e-4:
            fail(f"tick {i}: state {st} vs telemetry observer {r['observer_score']}, speed {r['speed_m_s']}")
    # The memory holds every fresh tick's ears and cues at full precision.
    memory = {}
    if (d / "memory.jsonl").exists():
        for line in open(d / "memory.jsonl"):
            m = json.loads(line)
            memory[round(m["t"], 6)] = m
    names = [c for c in meta["earshot"]["cues"].split(",") if c]
    matched = 0
    for _, ears in by_topic["/earshot/ears"]:
        m = memory.get(round(ears["t_s"], 6))
        if not ears["fresh"] or m is None:
            continue
        matched += 1
        if ears["left"] != m["left"] or ears["right"] != m["right"]:
            fail(f"t {ears['t_s']}: ears {ears} vs memory {m}")
        want = dict(zip(names, m.get("cues", [])))
        if sorted(ears["cues"]) != sorted(names) or any(abs(ears["cues"][k] - v) > 1e-6 for k, v in want.items()):
            fail(f"t {ears['t_s']}: cues {ears['cues']} vs memory {want} (cues {names})")
    if memory and matched == 0:
        fail("no fresh ears tick matched the memory")
    logs = by_topic["/earshot/events"]
    if [json.loads(l.message) for _, l in logs] != events:
        fail(f"/earshot/events holds {len(logs)} events, events.jsonl {len(events)}, or they differ")
    controllers = sorted(p.name for p in d.glob("controller-*.json"))
    if sorted(attachments) != controllers:
        fail(f"attachments {sorted(attachments)}, controller files {controllers}")
    for name in controllers:
        if json.loads(attachments[name]) != json.load(open(d / name)):
            fail(f"attachment {name} differs from the file")
    trail_points = check_trails(rows, by_topic["/earshot/trails"], scene_frame)
    frames = {x.parent_frame_id for _, m in by_topic["/tf"] for x in m.transforms}
    frames |= {x.child_frame_id for _, m in by_topic["/tf"] for x in m.transforms}
    layout_refs = check_layout(layout, topics, by_topic, frames) if layout else None
    print(json.dumps({"ticks": n, "channels": len(topics), "events": len(logs), "attachments": len(attachments), "memory_matched": matched, "cues": names, "counts": counts, "trail_points": trail_points, "layout_refs": layout_refs, "code_ticks": code_ticks}))


if __name__ == "__main__":
    if len(sys.argv) not in (2, 3):
        fail("usage: check_mcap.py RUN_DIR [LAYOUT]")
    main(*sys.argv[1:])
