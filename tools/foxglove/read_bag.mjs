// Decode every message of an MCAP bag with Foxglove's own libraries (@mcap/core,
// @foxglove/rosmsg, @foxglove/rosmsg2-serialization: what Foxglove's player uses) and
// print a JSON summary: per topic its schema, count, QoS and decode problems; the TF
// tree; marker counts; base_link against the odometry. Usage: node read_bag.mjs FILE.mcap
import { createHash } from "node:crypto";
import { readFile } from "node:fs/promises";

import { McapIndexedReader } from "@mcap/core";
import { parse } from "@foxglove/rosmsg";
import { MessageReader } from "@foxglove/rosmsg2-serialization";

const file = process.argv[2];
if (!file) {
  console.error("usage: node read_bag.mjs FILE.mcap");
  process.exit(2);
}
const bytes = new Uint8Array(await readFile(file));
const readable = {
  size: async () => BigInt(bytes.byteLength),
  read: async (offset, size) => bytes.subarray(Number(offset), Number(offset + size)),
};
const reader = await McapIndexedReader.Initialize({ readable });

const readers = new Map(); // schema id -> MessageReader
for (const schema of reader.schemasById.values()) {
  if (schema.encoding !== "ros2msg") throw new Error(`schema ${schema.name}: encoding ${schema.encoding}`);
  const text = new TextDecoder().decode(schema.data);
  readers.set(schema.id, new MessageReader(parse(text, { ros2: true })));
}

const topics = {};
const tfStatic = {};
const tfFrames = {};
const markerCounts = [];
const markerNamespaces = new Set();
const baseFromTf = [];
const baseFromOdom = [];
let robotDescription = null;
let firstJointState = null;
for (const channel of reader.channelsById.values()) {
  const schema = reader.schemasById.get(channel.schemaId);
  topics[channel.topic] = {
    type: schema.name, count: 0, trailing: 0, errors: 0,
    qos: channel.metadata.get("offered_qos_profiles") ?? "",
  };
}
for await (const message of reader.readMessages()) {
  const channel = reader.channelsById.get(message.channelId);
  const entry = topics[channel.topic];
  const msgReader = readers.get(channel.schemaId);
  let msg;
  try {
    msg = msgReader.readMessage(message.data);
  } catch (err) {
    entry.errors += 1;
    continue;
  }
  entry.count += 1;
  if (msgReader.lastReadHadTrailingBytes()) entry.trailing += 1;
  const type = entry.type;
  if (type === "tf2_msgs/msg/TFMessage") {
    const target = channel.topic === "/tf_static" ? tfStatic : tfFrames;
    for (const tf of msg.transforms) {
      target[tf.child_frame_id] = tf.header.frame_id;
      if (tf.child_frame_id === "base_link") {
        baseFromTf.push([Number(message.logTime), tf.transform.translation.x, tf.transform.translation.z]);
      }
    }
  } else if (type === "visualization_msgs/msg/MarkerArray") {
    markerCounts.push(msg.markers.length);
    for (const m of msg.markers) markerNamespaces.add(m.ns);
  } else if (type === "nav_msgs/msg/Odometry") {
    baseFromOdom.push([Number(message.logTime), msg.pose.pose.position.x, msg.pose.pose.position.z]);
  } else if (type === "std_msgs/msg/String" && channel.topic.endsWith("robot_description")) {
    robotDescription = createHash("sha256").update(msg.data, "utf8").digest("hex");
  } else if (type === "sensor_msgs/msg/JointState" && firstJointState === null) {
    firstJointState = { name: msg.name, position: Array.from(msg.position) };
  }
}
console.log(JSON.stringify({
  topics, tf_static: tfStatic, tf: tfFrames,
  marker_counts: { min: Math.min(...markerCounts), max: Math.max(...markerCounts), n: markerCounts.length },
  marker_namespaces: [...markerNamespaces].sort(),
  base_from_tf: baseFromTf, base_from_odom: baseFromOdom,
  robot_description_sha256: robotDescription, first_joint_state: firstJointState,
}));
