// Reads MCAP files the way Foxglove does for ROS 2 channels: the schema text parsed by
// @foxglove/rosmsg (ros2: true), every message decoded by @foxglove/rosmsg2-serialization.
// Usage: node foxglove_check.js FILE...  (NODE_PATH names the installed node_modules)
// Prints {"FILE": {"profile", "channels": {TOPIC: {"schema", "schemaEncoding",
// "messageEncoding", "count", "first", "errors": [..]}}}}; "first" is the first message decoded
// (bigints as numbers, typed arrays longer than 64 as {"len", "sum"}).
"use strict";
const fs = require("fs");
const { McapStreamReader } = require("@mcap/core");
const { loadDecompressHandlers } = require("@mcap/support");
const { parse } = require("@foxglove/rosmsg");
const { MessageReader } = require("@foxglove/rosmsg2-serialization");

function plain(v) {
  if (typeof v === "bigint") return Number(v);
  if (typeof v === "number") return Number.isNaN(v) ? "NaN" : v;
  if (ArrayBuffer.isView(v)) {
    const a = Array.from(v, plain);
    if (a.length > 64) return { len: a.length, sum: a.reduce((s, x) => s + x, 0) };
    return a;
  }
  if (Array.isArray(v)) return v.map(plain);
  if (v && typeof v === "object") {
    const o = {};
    for (const [k, x] of Object.entries(v)) o[k] = plain(x);
    return o;
  }
  return v;
}

async function check(path, decompressHandlers) {
  const reader = new McapStreamReader({ decompressHandlers, validateCrcs: true });
  reader.append(new Uint8Array(fs.readFileSync(path)));
  const schemas = new Map();
  const channels = new Map();
  const out = { profile: null, channels: {} };
  for (let rec; (rec = reader.nextRecord()); ) {
    if (rec.type === "Header") out.profile = rec.profile;
    else if (rec.type === "Schema") schemas.set(rec.id, rec);
    else if (rec.type === "Channel" && !channels.has(rec.id)) {
      const schema = schemas.get(rec.schemaId);
      const entry = {
        schema: schema ? schema.name : "",
        schemaEncoding: schema ? schema.encoding : "",
        messageEncoding: rec.messageEncoding,
        count: 0,
        first: null,
        errors: [],
      };
      let msgReader = null;
      try {
        if (!schema || schema.encoding !== "ros2msg" || rec.messageEncoding !== "cdr") {
          throw new Error("not a ROS 2 channel");
        }
        const defs = parse(new TextDecoder().decode(schema.data), { ros2: true });
        msgReader = new MessageReader(defs);
      } catch (e) {
        entry.errors.push(`schema: ${e.message}`);
      }
      out.channels[rec.topic] = entry;
      channels.set(rec.id, { entry, msgReader });
    } else if (rec.type === "Message") {
      const c = channels.get(rec.channelId);
      if (!c) continue;
      c.entry.count += 1;
      if (!c.msgReader) continue;
      try {
        const m = c.msgReader.readMessage(rec.data);
        // Up to 3 bytes of padding may follow a message; more means the payload does not
        // match the schema.
        const rest = rec.data.byteLength - c.msgReader.lastReadByteLength();
        if (rest > 3) c.entry.errors.push(`message ${c.entry.count - 1}: ${rest} bytes left over`);
        if (c.entry.first === null) c.entry.first = plain(m);
      } catch (e) {
        c.entry.errors.push(`message ${c.entry.count - 1}: ${e.message}`);
      }
    }
  }
  if (!reader.done()) throw new Error(`${path}: MCAP did not end cleanly`);
  return out;
}

(async () => {
  const handlers = await loadDecompressHandlers();
  const result = {};
  for (const p of process.argv.slice(2)) result[p] = await check(p, handlers);
  process.stdout.write(JSON.stringify(result));
})().catch((e) => {
  console.error(e.stack || String(e));
  process.exit(1);
});
