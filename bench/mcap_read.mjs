// Reads an MCAP log through with Foxglove's TypeScript reader (@mcap/core), as the app does,
// and prints what it found as JSON: messages, channels, schemas, message bytes.
//   npm install --prefix bench @mcap/core fzstd lz4js
//   node bench/mcap_read.mjs LOG.mcap
import { createReadStream } from "node:fs";
import { McapStreamReader } from "@mcap/core";
import { decompress as zstd } from "fzstd";
import lz4 from "lz4js";

const path = process.argv[2];
const reader = new McapStreamReader({
  decompressHandlers: {
    zstd: (data, size) => zstd(data, new Uint8Array(Number(size))),
    lz4: (data, size) => lz4.decompress(data, Number(size)),
  },
  validateCrcs: true,
});
let messages = 0, bytes = 0;
const channels = new Set(), schemas = new Set();
for await (const chunk of createReadStream(path)) {
  reader.append(chunk);
  for (let record; (record = reader.nextRecord()); ) {
    if (record.type === "Message") { messages += 1; bytes += record.data.byteLength; }
    else if (record.type === "Channel") channels.add(record.id);
    else if (record.type === "Schema") schemas.add(record.id);
  }
}
if (!reader.done()) throw new Error(`${path}: the file ends before the MCAP footer`);
console.log(JSON.stringify({ messages, channels: channels.size, schemas: schemas.size, bytes }));
