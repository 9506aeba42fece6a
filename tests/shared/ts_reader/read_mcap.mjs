// Reads an MCAP file with @mcap/core twice (indexed reader, using the summary section; stream
// reader, record by record) and prints per-topic message counts and channel schemas as JSON.
// Usage: node read_mcap.mjs FILE.mcap
import { open, readFile } from "node:fs/promises";

import { McapIndexedReader, McapStreamReader } from "@mcap/core";
import { FileHandleReadable } from "@mcap/nodejs";
import { loadDecompressHandlers } from "@mcap/support";

const file = process.argv[2];
const decompressHandlers = await loadDecompressHandlers();

const handle = await open(file, "r");
const indexed = await McapIndexedReader.Initialize({
  readable: new FileHandleReadable(handle),
  decompressHandlers,
});
const indexedCounts = {};
const channels = {};
for (const ch of indexed.channelsById.values()) {
  const schema = indexed.schemasById.get(ch.schemaId);
  channels[ch.topic] = {
    messageEncoding: ch.messageEncoding,
    schemaName: schema ? schema.name : null,
    schemaEncoding: schema ? schema.encoding : null,
  };
  indexedCounts[ch.topic] = 0;
}
for await (const msg of indexed.readMessages()) {
  const topic = indexed.channelsById.get(msg.channelId).topic;
  indexedCounts[topic] += 1;
  if (channels[topic].messageEncoding === "json") {
    JSON.parse(new TextDecoder().decode(msg.data)); // must be valid JSON for Foxglove
  }
}
await handle.close();

const stream = new McapStreamReader({ decompressHandlers, validateCrcs: true });
stream.append(new Uint8Array(await readFile(file)));
const streamCounts = {};
const topicById = new Map();
let record;
while ((record = stream.nextRecord()) !== undefined) {
  if (record.type === "Channel") {
    topicById.set(record.id, record.topic);
    streamCounts[record.topic] ??= 0;
  } else if (record.type === "Message") {
    streamCounts[topicById.get(record.channelId)] += 1;
  }
}

console.log(JSON.stringify({
  indexed: indexedCounts,
  stream: streamCounts,
  channels,
  statisticsMessageCount: indexed.statistics ? Number(indexed.statistics.messageCount) : null,
  streamDone: stream.done(),
}));
