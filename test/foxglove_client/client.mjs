// test_view.py's client of `impedance_cell view`, written with Foxglove's own packages: the WebSocket protocol
// client (@foxglove/ws-protocol) and the ROS 2 message reader (@foxglove/rosmsg2-serialization with the
// definitions parsed by @foxglove/rosmsg). Usage: node client.mjs URL TOPIC[,TOPIC...] COUNT
// Subscribes to the topics, decodes COUNT messages of each as Foxglove does, prints one JSON line per message
// ({topic, logTime, message}) and exits 0; exits 1 if they do not come within SECONDS (default 120).
import wsProtocol from "@foxglove/ws-protocol";
import rosmsg from "@foxglove/rosmsg";
import serialization from "@foxglove/rosmsg2-serialization";
import WebSocket from "ws";

const { FoxgloveClient } = wsProtocol; // (CommonJS packages: their exports by the default one)
const { parse } = rosmsg;
const { MessageReader } = serialization;
// foxglove-sdk's server (0.30) speaks the protocol under the name Foxglove's app now asks for; this client's
// own default (FoxgloveClient.SUPPORTED_SUBPROTOCOL, "foxglove.websocket.v1") is refused with HTTP 400
const SUBPROTOCOL = "foxglove.sdk.v1";

const [url, topicList, countText, secondsText = "120"] = process.argv.slice(2);
const topics = topicList.split(",");
const count = Number(countText);
const readers = new Map(); // subscription id -> {topic, reader}
const got = new Map(topics.map((t) => [t, 0]));
const lines = [];
const seen = { advertised: 0, subscribed: 0, closed: null, done: false }; // what happened, for the time-out's line
const client = new FoxgloveClient({ ws: new WebSocket(url, [SUBPROTOCOL]) });

const plain = (value) => JSON.stringify(value, (_, v) =>
  typeof v === "bigint" ? v.toString() : ArrayBuffer.isView(v) ? Array.from(v) : v);

client.on("advertise", (channels) => {
  for (const channel of channels) {
    if (!topics.includes(channel.topic) || channel.encoding !== "cdr") continue;
    const reader = new MessageReader(parse(channel.schema, { ros2: true }));
    readers.set(client.subscribe(channel.id), { topic: channel.topic, reader });
    seen.subscribed += 1;
  }
  seen.advertised += channels.length;
});
client.on("message", ({ subscriptionId, timestamp, data }) => {
  const sub = readers.get(subscriptionId);
  if (sub === undefined || got.get(sub.topic) >= count) return;
  const bytes = new Uint8Array(data.buffer, data.byteOffset, data.byteLength);
  const message = sub.reader.readMessage(bytes);
  lines.push(plain({ topic: sub.topic, logTime: timestamp, message }));
  got.set(sub.topic, got.get(sub.topic) + 1);
  if ([...got.values()].every((n) => n >= count)) {
    seen.done = true;
    client.close();
    process.stdout.write(lines.join("\n") + "\n", () => process.exit(0)); // (exit once it is written)
  }
});
client.on("error", (error) => {
  process.stderr.write(`client: ${error}\n`);
});
client.on("close", (event) => {
  if (seen.done) return;
  seen.closed = `${event.code} ${event.reason}`;
  process.stderr.write(`client: closed by the server (${seen.closed})\n`);
});
setTimeout(() => {
  process.stderr.write(`client: timed out with ${plain(Object.fromEntries(got))}, ${plain(seen)}\n`);
  process.exit(1);
}, Number(secondsText) * 1000);
