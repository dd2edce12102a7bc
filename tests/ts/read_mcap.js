#!/usr/bin/env node
// Reads MCAP files with the TypeScript reference implementation (@mcap/core) and prints, per file, one JSON
// line of what it found: per-message digests (topic, log_time, publish_time, sequence, sha256 of the data)
// from the streaming reader (file order) and from the indexed reader (via the summary), the channels,
// schemas, statistics, attachments and metadata. tests/test_independent_reader.py compares it with the
// Python side. Usage: node read_mcap.js FILE [FILE ...]
"use strict";

const crypto = require("node:crypto");
const fs = require("node:fs");
const { McapIndexedReader, McapStreamReader } = require("@mcap/core");
const { FileHandleReadable } = require("@mcap/nodejs");
const { loadDecompressHandlers } = require("@mcap/support");

const sha = (bytes) => crypto.createHash("sha256").update(bytes).digest("hex");

function metadataObject(map) {
  return Object.fromEntries([...map.entries()].sort());
}

function channelEntry(c) {
  return { topic: c.topic, message_encoding: c.messageEncoding, schema_id: c.schemaId,
           metadata: metadataObject(c.metadata) };
}

function schemaEntry(s) {
  return { name: s.name, encoding: s.encoding, data_sha256: sha(s.data) };
}

function statisticsEntry(s) {
  if (s === undefined) return null;
  return {
    message_count: String(s.messageCount), schema_count: s.schemaCount, channel_count: s.channelCount,
    attachment_count: s.attachmentCount, metadata_count: s.metadataCount, chunk_count: s.chunkCount,
    message_start_time: String(s.messageStartTime), message_end_time: String(s.messageEndTime),
    channel_message_counts: Object.fromEntries([...s.channelMessageCounts.entries()]
      .map(([k, v]) => [String(k), String(v)])),
  };
}

function readStreaming(path, decompressHandlers) {
  const reader = new McapStreamReader({ decompressHandlers, validateCrcs: true });
  reader.append(fs.readFileSync(path));
  const channels = {};
  const schemas = {};
  const messages = [];
  const attachments = [];
  const metadata = [];
  let header = null;
  let statistics = null;
  let inSummary = false;
  for (let r; (r = reader.nextRecord()); ) {
    switch (r.type) {
      case "Header": header = { profile: r.profile, library: r.library }; break;
      case "Schema": if (!inSummary && !(r.id in schemas)) schemas[r.id] = schemaEntry(r); break;
      case "Channel": if (!inSummary && !(r.id in channels)) channels[r.id] = channelEntry(r); break;
      case "Message": {
        const c = channels[r.channelId];
        if (c === undefined) throw new Error(`message on unknown channel ${r.channelId}`);
        messages.push([c.topic, String(r.logTime), String(r.publishTime), r.sequence, sha(r.data)]);
        break;
      }
      case "Attachment": attachments.push([r.name, r.mediaType, String(r.logTime), sha(r.data)]); break;
      case "Metadata": if (!inSummary) metadata.push([r.name, metadataObject(r.metadata)]); break;
      case "DataEnd": inSummary = true; break;
      case "Statistics": statistics = statisticsEntry(r); break;
      default: break;
    }
  }
  if (!reader.done()) throw new Error(`incomplete file: ${reader.bytesRemaining()} bytes not parsed`);
  return { header, channels, schemas, messages, attachments, metadata, statistics };
}

async function readIndexed(path, decompressHandlers) {
  const handle = await fs.promises.open(path, "r");
  try {
    const reader = await McapIndexedReader.Initialize({ readable: new FileHandleReadable(handle),
                                                        decompressHandlers });
    const messages = [];
    for await (const m of reader.readMessages({ validateCrcs: true })) {
      const c = reader.channelsById.get(m.channelId);
      messages.push([c.topic, String(m.logTime), String(m.publishTime), m.sequence, sha(m.data)]);
    }
    const attachments = [];
    for await (const a of reader.readAttachments({ validateCrcs: true })) {
      attachments.push([a.name, a.mediaType, String(a.logTime), sha(a.data)]);
    }
    const metadata = [];
    for await (const md of reader.readMetadata()) metadata.push([md.name, metadataObject(md.metadata)]);
    const channels = Object.fromEntries([...reader.channelsById.entries()].map(([k, c]) => [k, channelEntry(c)]));
    const schemas = Object.fromEntries([...reader.schemasById.entries()].map(([k, s]) => [k, schemaEntry(s)]));
    return {
      header: { profile: reader.header.profile, library: reader.header.library },
      channels, schemas, messages, attachments, metadata,
      statistics: statisticsEntry(reader.statistics),
      chunk_count: reader.chunkIndexes.length,
      summary_offset_opcodes: [...reader.summaryOffsetsByOpcode.keys()].sort((a, b) => a - b),
    };
  } finally {
    await handle.close();
  }
}

async function main() {
  const decompressHandlers = await loadDecompressHandlers();
  for (const path of process.argv.slice(2)) {
    const out = { file: path };
    for (const [key, fn] of [["stream", readStreaming], ["indexed", readIndexed]]) {
      try {
        out[key] = await fn(path, decompressHandlers);
      } catch (e) {
        out[key] = { error: String(e && e.message ? e.message : e) };
      }
    }
    process.stdout.write(JSON.stringify(out) + "\n");
  }
}

main().catch((e) => {
  process.stderr.write(`read_mcap.js: ${e && e.stack ? e.stack : e}\n`);
  process.exit(1);
});
