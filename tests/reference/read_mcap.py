"""Reads a StimLoop recording with the reference MCAP reader (Python `mcap` from PyPI) and prints
what tests/recording.rs compares with what it wrote, as one JSON object:

  library, profile        the MCAP header
  topics                  {topic: {"count", "schema", "schema_encoding", "message_encoding"}}
  missing_required        messages lacking a field their JSON Schema requires (should be 0)
  metadata                {name: sorted keys}, and profile_toml / format_version from them
  attachments             {name: [size, FNV-1a 64 of the bytes]}
  elbow_angle_deg         every /elbow angle, in log-time order
  cadence_rpm, target_rpm every /crank cadence and /crank/target target (cycling), in order
  levels                  every /stimulation level list, in log-time order
  session_kinds           the /session messages' kinds
  safety_texts            the /safety messages' texts
  first_log_time, last_log_time (ns)

With --digests also (to compare a recording with its anonymised copy):

  messages                [topic, sequence, log_time, publish_time, SHA-256 of the data] of
                          every message, in file order
  started                 the /session "started" message
  session_info            the session info of the stimloop.recording metadata

Usage: python read_mcap.py FILE.mcap [--digests]
"""

import hashlib

import json
import sys

from mcap.reader import make_reader


def fnv1a64(data):
    h = 0xCBF29CE484222325
    for b in data:
        h = ((h ^ b) * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return h


def main(path, digests=False):
    out = {
        "topics": {},
        "missing_required": 0,
        "metadata": {},
        "attachments": {},
        "elbow_angle_deg": [],
        "cadence_rpm": [],
        "target_rpm": [],
        "levels": [],
        "session_kinds": [],
        "safety_texts": [],
        "first_log_time": None,
        "last_log_time": None,
    }
    with open(path, "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        out["library"] = header.library
        out["profile"] = header.profile
        required = {}
        if digests:
            out["messages"] = [
                [
                    channel.topic,
                    message.sequence,
                    message.log_time,
                    message.publish_time,
                    hashlib.sha256(message.data).hexdigest(),
                ]
                for _, channel, message in reader.iter_messages(log_time_order=False)
            ]
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            topic = out["topics"].setdefault(
                channel.topic,
                {
                    "count": 0,
                    "schema": schema.name,
                    "schema_encoding": schema.encoding,
                    "message_encoding": channel.message_encoding,
                },
            )
            topic["count"] += 1
            if schema.id not in required:
                required[schema.id] = json.loads(schema.data).get("required", [])
            body = json.loads(message.data)
            if any(key not in body for key in required[schema.id]):
                out["missing_required"] += 1
            if out["first_log_time"] is None:
                out["first_log_time"] = message.log_time
            out["last_log_time"] = message.log_time
            if channel.topic == "/elbow":
                out["elbow_angle_deg"].append(body["angle_deg"])
            elif channel.topic == "/crank":
                out["cadence_rpm"].append(body["cadence_rpm"])
            elif channel.topic == "/crank/target":
                out["target_rpm"].append(body["target_rpm"])
            elif channel.topic == "/stimulation":
                out["levels"].append(body["levels"])
            elif channel.topic == "/session":
                out["session_kinds"].append(body["kind"])
                if digests and body["kind"] == "started":
                    out["started"] = body
            elif channel.topic == "/safety":
                out["safety_texts"].append(body["text"])
        for record in reader.iter_metadata():
            out["metadata"][record.name] = sorted(record.metadata)
            if record.name == "stimloop.profile":
                out["profile_toml"] = record.metadata["toml"]
            if record.name == "stimloop.recording":
                out["format_version"] = record.metadata["format_version"]
                if digests:
                    out["session_info"] = json.loads(record.metadata["session_info"])
        for attachment in reader.iter_attachments():
            out["attachments"][attachment.name] = [
                len(attachment.data),
                fnv1a64(attachment.data),
            ]
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main(sys.argv[1], "--digests" in sys.argv[2:])
