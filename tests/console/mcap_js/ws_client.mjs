// The Foxglove WebSocket protocol's reference client (@foxglove/ws-protocol's FoxgloveClient) over
// node's WebSocket, offering only "foxglove.websocket.v1" (as Lichtblick and older Foxglove Studio do).
// usage: node --experimental-websocket ws_client.mjs URL TOPIC[,TOPIC...] COUNT TIMEOUT_S
// Prints one JSON line: {subprotocol, server, channels: {topic: {schemaName, encoding}}, received: {topic: [messages]}}.
import wsProtocol from "@foxglove/ws-protocol";

const { FoxgloveClient } = wsProtocol;

const [url, topicList, countArg, timeoutArg] = process.argv.slice(2);
const topics = new Set(topicList.split(","));
const want = Number(countArg);
const out = { subprotocol: null, server: null, channels: {}, received: {} };
for (const t of topics) out.received[t] = [];

const ws = new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
const client = new FoxgloveClient({ ws });
const subs = new Map();
const decoder = new TextDecoder();
const finish = (code) => { client.close(); console.log(JSON.stringify(out)); process.exit(code); };
const timer = setTimeout(() => { console.error("timed out"); finish(1); }, Number(timeoutArg) * 1000);

client.on("open", () => { out.subprotocol = ws.protocol; });
client.on("error", (e) => { console.error(`error: ${e?.message ?? e}`); clearTimeout(timer); finish(1); });
client.on("close", (e) => { console.error(`closed: ${e?.code} ${e?.reason}`); clearTimeout(timer); finish(1); });
client.on("serverInfo", (info) => { out.server = info.name; });
client.on("advertise", (channels) => {
  for (const ch of channels) {
    if (!topics.has(ch.topic) || out.channels[ch.topic]) continue;
    out.channels[ch.topic] = { schemaName: ch.schemaName, encoding: ch.encoding, schemaEncoding: ch.schemaEncoding };
    subs.set(client.subscribe(ch.id), ch.topic);
  }
});
client.on("message", ({ subscriptionId, data }) => {
  const topic = subs.get(subscriptionId);
  const bytes = new Uint8Array(data.buffer, data.byteOffset, data.byteLength);
  out.received[topic].push(JSON.parse(decoder.decode(bytes)));
  if ([...topics].every((t) => out.received[t].length >= want)) { clearTimeout(timer); finish(0); }
});
