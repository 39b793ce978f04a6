// Read an MCAP file completely with @mcap/core (the reader the Foxglove app and Lichtblick use)
// and print one JSON line: {reader, messages, topics: {topic: count}, start, end, chunks, crc}.
// usage: node read_mcap.mjs indexed|stream FILE
// Exits non-zero with the reader's error text on stderr when the file does not read.
import { open, readFile } from "node:fs/promises";
import { McapIndexedReader, McapStreamReader } from "@mcap/core";
import { decompress } from "fzstd";

const decompressHandlers = {
  zstd: (buffer, size) => decompress(buffer, new Uint8Array(Number(size))),
};

function tally(out, msg, channels) {
  const topic = channels.get(msg.channelId)?.topic ?? `#${msg.channelId}`;
  out.topics[topic] = (out.topics[topic] ?? 0) + 1;
  out.messages += 1;
  const t = msg.logTime;
  if (out.start === null || t < out.start) out.start = t;
  if (out.end === null || t > out.end) out.end = t;
  JSON.parse(new TextDecoder("utf-8", { fatal: true }).decode(msg.data)); // every payload is JSON
}

async function indexed(path) {
  const fh = await open(path, "r");
  try {
    const { size } = await fh.stat();
    const readable = {
      size: async () => BigInt(size),
      read: async (offset, length) => {
        const buf = new Uint8Array(Number(length));
        const { bytesRead } = await fh.read(buf, 0, Number(length), Number(offset));
        if (bytesRead !== Number(length)) throw new Error(`short read at ${offset}`);
        return buf;
      },
    };
    const reader = await McapIndexedReader.Initialize({ readable, decompressHandlers });
    const out = { reader: "McapIndexedReader", messages: 0, topics: {}, start: null, end: null,
                  chunks: reader.chunkIndexes.length, statistics: Number(reader.statistics?.messageCount ?? -1),
                  dataSectionCrc: reader.dataSectionCrc ?? 0 };
    let last = -1n;
    for await (const msg of reader.readMessages({ validateCrcs: true })) {
      if (msg.logTime < last) throw new Error("messages out of log-time order");
      last = msg.logTime;
      tally(out, msg, reader.channelsById);
    }
    return out;
  } finally {
    await fh.close();
  }
}

async function stream(path) {
  const reader = new McapStreamReader({ decompressHandlers, validateCrcs: true });
  const data = await readFile(path);
  const out = { reader: "McapStreamReader", messages: 0, topics: {}, start: null, end: null, chunks: 0, footer: false };
  const channels = new Map();
  for (let off = 0; off < data.length; off += 65536) { // as a network stream would deliver it
    reader.append(data.subarray(off, Math.min(data.length, off + 65536)));
    for (let rec; (rec = reader.nextRecord()); ) {
      if (rec.type === "Channel") channels.set(rec.id, rec);
      else if (rec.type === "Message") tally(out, rec, channels);
      else if (rec.type === "Footer") out.footer = true;
    }
  }
  if (!reader.done()) throw new Error(`stream ended before the footer (${reader.bytesRemaining()} bytes unparsed)`);
  return out;
}

const [mode, path] = process.argv.slice(2);
try {
  const out = await (mode === "indexed" ? indexed(path) : stream(path));
  console.log(JSON.stringify(out, (k, v) => (typeof v === "bigint" ? v.toString() : v)));
} catch (err) {
  console.error(`${mode}: ${err.message ?? err}`);
  process.exit(1);
}
